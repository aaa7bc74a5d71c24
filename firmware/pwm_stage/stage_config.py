# The stage's parameters: one table, the only definition. The board reads them from
# stage_config.json (written by `quadfly firmware install` from config/pwm_stage.yaml); the
# simulator builds its validated parameter set from this same table (quad_sim_node/pwm_stage.py).
# A missing, unknown or out-of-range value stops the stage at boot with the name and the value.

# (name, kind, lo, hi, unit, doc); bounds inclusive.
SPEC = (
    ("system_id", "int", 1, 255, "", "MAVLink system id of the vehicle"),
    ("component_id", "int", 1, 255, "", "MAVLink component id of the stage"),
    ("gcs_system_id", "int", 1, 255, "", "system id of the bridge: commands from any other are refused"),
    ("gcs_component_id", "int", 0, 255, "", "component id of the bridge"),
    ("link_id", "int", 0, 255, "", "MAVLink 2 signing link id of the stage's own frames"),
    ("require_signed", "bool", None, None, "", "refuse frames that are not signed with the key"),
    ("baud", "int", 1200, 1000000, "bit/s", "UART from the radio, 8N1"),
    ("uart_rxbuf_bytes", "int", 64, 8192, "B", "UART receive buffer (bytes beyond it are lost)"),
    ("rx_bytes_per_step", "int", 16, 4096, "B", "at most this many bytes are read and parsed per loop step"),
    ("loop_period_s", "float", 0.0002, 0.02, "s", "pause between two loop steps"),
    ("pwm_freq_hz", "float", 50.0, 500.0, "Hz", "ESC pulse rate (the paper's stage: 496 Hz)"),
    ("pwm_min_us", "int", 800, 1500, "us", "stopped; the lowest pulse a frame may carry"),
    ("pwm_max_us", "int", 1500, 2200, "us", "full thrust; the highest pulse a frame may carry"),
    ("hold_s", "float", 0.0, 5.0, "s", "link loss: the last pulses are kept this long"),
    ("ramp_end_s", "float", 0.01, 10.0, "s", "link loss: pulses ramp to pwm_min_us by this age, then a latched disarm"),
    ("heartbeat_period_s", "float", 0.1, 10.0, "s", "HEARTBEAT period"),
    ("telemetry_period_s", "float", 0.01, 10.0, "s", "SERVO_OUTPUT_RAW period"),
    ("sys_status_period_s", "float", 0.1, 10.0, "s", "SYS_STATUS (battery voltage, link errors) period"),
    ("watchdog_timeout_s", "float", 0.05, 8.0, "s", "hardware watchdog: a loop that stalls this long resets the board"),
    ("kill_input", "bool", None, None, "", "a GPIO kill switch is wired (stage_pins.KILL)"),
    ("kill_active_low", "bool", None, None, "", "the kill input is asserted when the pin reads 0 (switch to ground)"),
    ("battery_divider", "float", 1.0, 30.0, "", "battery voltage / ADC pin voltage (resistor divider)"),
    ("adc_ref_v", "float", 1.0, 5.0, "V", "ADC full scale"),
    ("battery_filter_s", "float", 0.0, 10.0, "s", "time constant of the battery voltage low-pass"),
)

# The keys the simulator takes from its link section (stage_link) instead of the stage section.
LINK_KEYS = ("system_id", "component_id", "gcs_system_id", "gcs_component_id", "link_id", "require_signed", "baud")


def _bad(name, value, why):
    raise ValueError("stage_config: %s = %r: %s" % (name, value, why))


def check(cfg, skip=()):
    """A validated copy of ``cfg`` (a dict); ValueError naming the field and the value otherwise.
    ``skip``: names that ``cfg`` does not carry (the simulator's stage section has no LINK_KEYS)."""
    out = {}
    names = []
    for name, kind, lo, hi, unit, doc in SPEC:
        if name in skip:
            continue
        names.append(name)
        if name not in cfg:
            _bad(name, None, "missing")
        v = cfg[name]
        if kind == "bool":
            if v is not True and v is not False:
                _bad(name, v, "must be true or false")
        else:
            if v is True or v is False or not isinstance(v, (int, float)):
                _bad(name, v, "must be a number")
            if kind == "int":
                if not isinstance(v, int):
                    _bad(name, v, "must be an integer")
            else:
                v = float(v)
                if v != v or v in (float("inf"), float("-inf")):
                    _bad(name, v, "must be finite")
            if v < lo or v > hi:
                _bad(name, v, "must lie in [%s, %s] %s" % (lo, hi, unit))
        out[name] = v
    for name in cfg:
        if name not in names:
            _bad(name, cfg[name], "unknown parameter")
    if out["ramp_end_s"] <= out["hold_s"]:
        _bad("ramp_end_s", out["ramp_end_s"], "must be after hold_s = %s" % out["hold_s"])
    if out["pwm_min_us"] >= out["pwm_max_us"]:
        _bad("pwm_min_us", out["pwm_min_us"], "must be below pwm_max_us = %s" % out["pwm_max_us"])
    if 1e6 / out["pwm_freq_hz"] <= out["pwm_max_us"]:
        _bad("pwm_freq_hz", out["pwm_freq_hz"], "its period must be longer than pwm_max_us = %s" % out["pwm_max_us"])
    if out["watchdog_timeout_s"] <= 4 * out["loop_period_s"]:
        _bad("watchdog_timeout_s", out["watchdog_timeout_s"], "must be well above loop_period_s")
    return out
