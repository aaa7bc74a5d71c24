# The stage on its board: the only file that touches ``machine``. ``machine`` and ``clock`` are handed
# in (main.py passes MicroPython's own; the simulator and the tests pass their stand-ins), so this glue
# runs in CI as well. Files on the board: main.py, stage_*.py, stage_config.json, stage.key.
import binascii
import json

import stage_config
import stage_core
import stage_pins as pins

CONFIG_FILE = "stage_config.json"
KEY_FILE = "stage.key"


class Hardware:
    def __init__(self, uart, pwms, wdt, kill, adc):
        self.uart = uart
        self.pwms = pwms
        self.wdt = wdt
        self.kill = kill
        self.adc = adc


def read_key(text):
    """The signing key file: 64 hex characters (32 bytes), as `quadfly keygen` writes it."""
    text = text.strip()
    if len(text) != 64:
        raise ValueError("stage.key: a key is 64 hex characters (32 bytes), found %d characters" % len(text))
    return binascii.unhexlify(text)


def open_hardware(machine, cfg):
    """UART, four PWM outputs at minimum pulses, the watchdog, the kill input, the battery ADC."""
    lo_ns = cfg["pwm_min_us"] * 1000
    freq = int(cfg["pwm_freq_hz"] + 0.5)
    pwms = [machine.PWM(machine.Pin(p), freq=freq, duty_ns=lo_ns) for p in pins.ESC]
    uart = machine.UART(pins.UART_ID, baudrate=cfg["baud"], tx=machine.Pin(pins.UART_TX),
                        rx=machine.Pin(pins.UART_RX), rxbuf=cfg["uart_rxbuf_bytes"], timeout=0)
    kill = None
    if cfg["kill_input"]:
        pull = machine.Pin.PULL_UP if cfg["kill_active_low"] else machine.Pin.PULL_DOWN
        kill = machine.Pin(pins.KILL, machine.Pin.IN, pull)
    adc = machine.ADC(machine.Pin(pins.BATTERY_ADC))
    wdt = machine.WDT(timeout=int(cfg["watchdog_timeout_s"] * 1000 + 0.5))
    return Hardware(uart, pwms, wdt, kill, adc)


def build(machine, clock, cfg, key):
    """The stage on ``machine`` with a validated copy of ``cfg`` (a dict) and ``key`` (bytes or None)."""
    cfg = stage_config.check(cfg)
    return stage_core.Stage(cfg, key, open_hardware(machine, cfg), clock)


def load(open_file):
    """(config dict, key) from the board's files."""
    with open_file(CONFIG_FILE) as f:
        cfg = json.load(f)
    try:
        with open_file(KEY_FILE) as f:
            key = read_key(f.read())
    except OSError:
        key = None
    return cfg, key


def maintenance(machine, cfg):
    """The kill input asserted at power-up: the stage does not start (no PWM signal, no watchdog), so
    that mpremote can reach the REPL to reinstall. (The RP2040's watchdog cannot be stopped: a running
    stage interrupted from USB resets the board within watchdog_timeout_s.)"""
    if not cfg["kill_input"]:
        return False
    low = cfg["kill_active_low"]
    pin = machine.Pin(pins.KILL, machine.Pin.IN, machine.Pin.PULL_UP if low else machine.Pin.PULL_DOWN)
    return pin.value() == (0 if low else 1)


def main(machine, clock):
    cfg, key = load(open)
    cfg = stage_config.check(cfg)
    if maintenance(machine, cfg):
        print("pwm_stage: kill input asserted at power-up: maintenance, the stage is not running")
        return None
    stage = build(machine, clock, cfg, key)
    pause_us = int(stage.cfg["loop_period_s"] * 1000000 + 0.5)
    try:
        while True:
            stage.step()
            clock.sleep_us(pause_us)
    except BaseException:
        # Minimum pulses before the exception ends the loop; the watchdog then resets the board.
        for p in stage.hw.pwms:
            p.duty_ns(stage.pwm_min * 1000)
        raise
