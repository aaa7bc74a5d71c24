# The bridge (node quad_bridge): mixer and thrust map of the vehicle as calibrated, and the link.
quad_bridge:
  ros__parameters:
    encoding: pwm                 # pwm: RC_CHANNELS_OVERRIDE ch 1-4 [us] | actuator_controls: SET_ACTUATOR_CONTROL_TARGET
    command_timeout_s: 0.05       # a command older than this is never sent (the stage's failsafe acts)
    max_stamp_offset_s: 0.5       # |stamp - clock - offset| above this: refused (stamp_offset_dropped)
    estimate_stamp_offset: false  # true: remove a constant offset (stamps on the mocap PC's clock, as the
                                  # controller's input.estimate_stamp_offset); the age is then the latency above the usual
    stamp_offset_window: 32       # offset estimate: median of the last 32 commands
    heartbeat_period_s: 1.0
    ack_timeout_s: 0.2
    ack_retries: 10
    vehicle_state_period_s: 0.1   # vehicle_state (for the controller's interlocks): 10 Hz and on every change
    timesync_period_s: 1.0        # the link's round trip: one TIMESYNC a second (60 B: 1 % of 57 600 baud)
    timesync_timeout_s: 1.0       # unanswered within this: lost
    timesync_window: 60           # RTT median/p95 and loss over the last 60 requests (a minute)
    actuator_torque_max_nm: [0.5, 0.5, 0.1]
    actuator_thrust_max_n: 12.42
    mixer:
      frame: x
      # x frame, 0.225 m arms, PX4 order FR, BL, FL, BR (as measured on the vehicle)
      positions_flu_m: [0.1591, -0.1591, -0.1591, 0.1591, 0.1591, 0.1591, -0.1591, -0.1591]
      yaw_signs: [-1.0, -1.0, 1.0, 1.0]
      yaw_moment_coeff_m: 0.016
      thrust_min_n: 0.1           # what a motor gives at the idle pulse
      thrust_max_n: 3.08
    thrust_map:
      pwm_min_us: 1000.0          # ESC endpoints
      pwm_idle_us: 1100.0
      pwm_max_us: 2000.0
      # f = c + b x + a x^2, x = (u - deadband)/(2000 - deadband): a bench calibration, one curve for all
      # four motors (the vehicle's true curves differ by ~1 %: config/sim_flight.yaml stage.curve).
      deadband_us: [1050.0, 1050.0, 1050.0, 1050.0]
      coeff_a_n: [2.18, 2.18, 2.18, 2.18]
      coeff_b_n: [0.85, 0.85, 0.85, 0.85]
      coeff_c_n: [0.05, 0.05, 0.05, 0.05]
      # The curve above was measured at 11.1 V; at equal pulse thrust goes as (V/11.1)^k with the battery
      # voltage the stage reports (SYS_STATUS), clamped to [9.0, 12.8] V (3S LiPo).
      voltage_ref_v: 11.1
      voltage_exponent: 2.0
      voltage_min_v: 9.0
      voltage_max_v: 12.8
    link:
      transport: udp              # udp | serial (an XBee or any radio: serial_device + baud)
      udp_local: 127.0.0.1:14650
      udp_remote: 127.0.0.1:14660
      serial_device: /dev/ttyUSB0
      baud: 57600
      capacity_bytes_per_s: 5760.0   # 57 600 baud 8N1; an XBee ZB really gives ~4400 B/s
      key_file: ''                # 32-byte key, mode 600: ./quadfly keygen FILE
      require_signed: true
      link_id: 1
      system_id: 255
      component_id: 190
      target_system: 1
      target_component: 1
