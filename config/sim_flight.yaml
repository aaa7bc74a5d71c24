# The simulated world for flights at the motion-capture rate (node quad_sim). Use together with
# paper_vehicle.yaml (mass, inertia, plant step): --params-file paper_vehicle.yaml --params-file sim_flight.yaml
quad_sim:
  ros__parameters:
    rigid_body: quad              # impersonates vrpn_mocap: /vrpn_mocap/quad/pose and /twist
    world_frame_id: world
    mode: lockstep                # lockstep (deterministic, CI) | realtime
    lockstep_timeout_s: 0.5       # wall time to wait for the command of a pose before stepping on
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
      twist_angular_frame: body
      seed: 1
    allow_network_discovery: false  # the sim impersonates vrpn_mocap: it starts only with discovery on this
                                    # host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), never on domain 0 or on
                                    # a domain a real flight holds (docs/design.md, "Isolation")
    actuator_input: wrench        # wrench: command_wrench -> the vehicle's mixer | mavlink: the PWM stage (HIL)
    # Emulated onboard PWM stage (actuator_input: mavlink). Its ESC/rotor curve is the vehicle's *true*
    # one; the bridge has its own calibration (config/bridge.yaml), a little off, as in reality.
    stage:
      hold_s: 0.1                 # link loss: keep the last pulses...
      ramp_end_s: 0.5             # ...then ramp thrust to zero by 0.5 s, then disarm (latched)
      heartbeat_period_s: 1.0
      telemetry_period_s: 0.1
      actuator_torque_max_nm: [0.5, 0.5, 0.1]
      actuator_thrust_max_n: 12.42
      curve:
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
