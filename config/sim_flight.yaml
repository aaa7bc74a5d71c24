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
    disturbances:
      force_w_n: [0.0, 0.0, 0.0]
      torque_b_nm: [0.0, 0.0, 0.0]
      gust_force_w_n: [0.0, 0.0, 0.0]
      gust_start_s: 0.0
      gust_duration_s: 0.0
