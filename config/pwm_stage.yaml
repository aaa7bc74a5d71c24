# The onboard PWM stage on a real board (Raspberry Pi Pico): `quadfly firmware install --port PORT`
# validates this section with the firmware's own table (firmware/pwm_stage/stage_config.py) and writes
# it to the board as stage_config.json. The ids must be the bridge's targets (config/bridge.yaml).
pwm_stage:
  ros__parameters:
    system_id: 1                 # = the bridge's link.target_system
    component_id: 1              # = the bridge's link.target_component
    gcs_system_id: 255           # the bridge (link.system_id); frames from anyone else are refused
    gcs_component_id: 190
    link_id: 2                   # signing link id of the stage's own frames
    require_signed: true
    baud: 57600                  # the radio's UART rate, 8N1
    uart_rxbuf_bytes: 1024
    rx_bytes_per_step: 256       # bounded work per loop step: no input stream can hold off the failsafe
    loop_period_s: 0.0005
    pwm_freq_hz: 496.0           # the paper's stage; the ESCs must take it (most BLHeli/AM32 ESCs do)
    pwm_min_us: 1000             # = the bridge's thrust_map.pwm_min_us; accepted pulses [1000, 2000]
    pwm_max_us: 2000
    hold_s: 0.1
    ramp_end_s: 0.5
    heartbeat_period_s: 1.0
    telemetry_period_s: 0.1
    sys_status_period_s: 0.5
    watchdog_timeout_s: 0.1
    kill_input: true             # a switch from GP15 to ground
    kill_active_low: true
    battery_divider: 4.0         # 30 kOhm / 10 kOhm: 12.6 V -> 3.15 V at GP26
    adc_ref_v: 3.3
    battery_filter_s: 0.5
