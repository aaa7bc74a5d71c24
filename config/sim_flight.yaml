# The simulated world for flights at the motion-capture rate (node quad_sim). Use together with
# paper_vehicle.yaml (mass, inertia, plant step): --params-file paper_vehicle.yaml --params-file sim_flight.yaml
quad_sim:
  ros__parameters:
    rigid_body: quad              # impersonates vrpn_mocap: /vrpn_mocap/quad/pose and /twist
    world_frame_id: world
    mode: lockstep                # lockstep (deterministic, CI) | realtime
    lockstep_timeout_s: 0.5       # wall time to wait for the command of a pose before stepping on
    lockstep_recorder_max_lag_s: 0.05   # wait for the recorder (quad_recorder ~/progress): at most 50 ms behind, no loss
    lockstep_recorder_timeout_s: 5.0    # a recorder not caught up within this (wall) is gone (killed): the flight goes on without it.
                                        # Not lockstep_timeout_s: a recorder stalled 1-2 s on a loaded host (it writes to disk)
                                        # would be left behind and lose what its queues cannot hold
    lockstep_recorder_topic: /quad_recorder/progress
    realtime_factor: 1.0          # realtime mode: simulated seconds per wall second
    command_timeout_s: 0.1        # a command older than this stops the motors
    odom_rate_hz: 100.0           # ground truth on ~/odom
    start_pos_enu_m: [0.0, 0.0, 0.0]
    start_yaw_rad: 0.0
    motors:
      model: motors
      # x frame, 0.225 m from the centre (paper Sec. III-A), PX4 order: FR, BL, FL, BR.
      positions_flu_m: [0.1591, -0.1591, -0.1591, 0.1591, 0.1591, 0.1591, -0.1591, -0.1591]
      yaw_signs: [-1.0, -1.0, 1.0, 1.0]
      yaw_moment_coeff_m: 0.016
      thrust_max_n: 3.105         # thrust-to-weight 3 (4 x 3.105 N = 3 x 0.422 kg x 9.81)
      thrust_min_n: 0.0
      time_constant_s: 0.03
    mocap:
      rate_hz: 75.0
      latency_s: 0.010
      jitter_s: 0.001
      position_noise_m: 0.0005    # sub-millimetre, as a calibrated Vicon/OptiTrack volume
      attitude_noise_rad: 0.002
      velocity_noise_mps: 0.01
      angular_velocity_noise_rps: 0.02
      dropout_probability: 0.0
      outage_start_s: 0.0
      outage_duration_s: 0.0
      twist_angular_frame: world  # as vrpn_mocap: axis-angle of VRPN's vel_quat, world frame
      stream_velocity: true       # false: a server without velocities (no twist topic at all)
      driver_poll_hz: 100.0       # vrpn_mocap update_freq: faster servers arrive in bursts
      driver_message_spacing_s: 2.0e-6
      stamps: driver              # driver: its clock at publication (default) | server: use_vrpn_timestamps
      server_clock_offset_s: 0.0  # stamps: server: the mocap PC's clock minus this computer's
      seed: 1
    allow_network_discovery: false  # the sim impersonates vrpn_mocap: it starts only with discovery on this
                                    # host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), never on domain 0 or on
                                    # a domain a real flight holds (docs/design.md, "Isolation")
    actuator_input: wrench        # wrench: command_wrench -> the vehicle's mixer | mavlink: the PWM stage (HIL)
    # Onboard PWM stage (actuator_input: mavlink): the firmware of firmware/pwm_stage on a simulated board.
    # stage: the firmware's own parameters (ids, signing and baud come from stage_link below);
    # config/pwm_stage.yaml has the same keys for a real board.
    stage:
      uart_rxbuf_bytes: 1024
      rx_bytes_per_step: 256       # bounded work per loop step: no input stream can hold off the failsafe
      loop_period_s: 0.001
      pwm_freq_hz: 496.0           # the paper's stage
      pwm_min_us: 1000             # accepted pulses: [pwm_min_us, pwm_max_us], a frame with any outside is refused
      pwm_max_us: 2000
      hold_s: 0.1                  # link loss: keep the last pulses...
      ramp_end_s: 0.5              # ...then ramp them to pwm_min_us by 0.5 s, then disarm (latched)
      heartbeat_period_s: 1.0
      telemetry_period_s: 0.1
      sys_status_period_s: 0.5
      watchdog_timeout_s: 0.1
      kill_input: false
      kill_active_low: true
      battery_divider: 4.0         # e.g. 30 kOhm / 10 kOhm
      adc_ref_v: 3.3
      battery_filter_s: 0.5
    # The simulated board around the firmware.
    stage_board:
      ticks_start_us: 1063741824   # 2**30 - 10 s: the firmware's ticks_us wraps 10 s after boot
      battery_v: 11.1              # constant (the ESC curve below is the vehicle's at this voltage)
    # The vehicle's *true* ESC/rotor curve (physics); the bridge has its own calibration
    # (config/bridge.yaml), a little off, as in reality.
    esc:
      pwm_min_us: 1000.0
      pwm_max_us: 2000.0
      deadband_us: [1050.0, 1050.0, 1050.0, 1050.0]
      coeff_a_n: [2.205, 2.18, 2.23, 2.20]
      coeff_b_n: [0.85, 0.85, 0.85, 0.85]
      coeff_c_n: [0.05, 0.05, 0.05, 0.05]
    stage_link:
      transport: udp
      udp_local: 127.0.0.1:14660
      udp_remote: ''
      serial_device: ''
      baud: 57600
      capacity_bytes_per_s: 5760.0
      key_file: ''
      require_signed: false
      link_id: 2
      system_id: 1
      component_id: 1
      target_system: 255
      target_component: 190
    disturbances:
      force_w_n: [0.0, 0.0, 0.0]
      torque_b_nm: [0.0, 0.0, 0.0]
      gust_force_w_n: [0.0, 0.0, 0.0]
      gust_start_s: 0.0
      gust_duration_s: 0.0
