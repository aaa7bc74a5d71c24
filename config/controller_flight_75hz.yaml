# The controller node (sosm_controller) for flights at the 75 Hz motion-capture rate.
# Gains: the paper's law with a gain set for 75 Hz, 10 ms latency and 30 ms motor lag; check it with
#   ./quadfly gains check --gains config/controller_flight_75hz.yaml --rate 75 --latency 0.01 --motor-lag 0.03
#   measured: spectral radius 0.979, least damping 0.68, delay margin 67 ms
# and behind a radio (25 ms one way: the realistic world, docs/tracking-mode.md), what HIL flies by default:
#   ./quadfly gains check --gains config/controller_flight_75hz.yaml --rate 75 --latency 0.01 --link-latency 0.025 --motor-lag 0.03
#   measured: spectral radius 0.980, least damping 0.36, delay margin 42 ms
# (docs/flight-gains.md; test_margins checks these). The paper's 1 kHz gains diverge at this rate.
sosm_controller:
  ros__parameters:
    rigid_body: quad
    watchdog_period_s: 0.01
    diagnostics_period_s: 1.0
    publish_internal_signals: true
    mode: paper                         # paper: eqs. 38/44 as written | tracking: config/controller_tracking_75hz.yaml
    input:
      world_frame_id: world
      velocity_source: twist            # twist | pose_difference (mocap servers without velocities)
      twist_angular_frame: body         # world | body: frame of the twist's angular velocity
      pair_tolerance_s: 0.002
      velocity_filter_tau_s: 0.02
      max_quaternion_norm_error: 0.05
      max_sample_gap_s: 0.1
    gains:
      kd_diag: [0.02, 0.02, 0.04]       # K_d [N m s/rad]: K_d T/J ~ 0.13 at 75 Hz
      gamma_diag: [0.001, 0.001, 0.001]
      alpha: 9.0
      k_sd: 50.0                        # S_d fades within ~4 samples at 75 Hz
      sigma_max: 10.0                   # |gamma sigma| <= 0.01 rad/s
      k1: 0.02
      k2: 0.02
      k1_bar: 0.02
      k2_bar: 0.02
      l1: 4.0
      l2: 4.0
      mass_kg: 0.422
      gravity_mps2: 9.81
    # used in mode: tracking only (see config/controller_tracking_75hz.yaml)
    tracking:
      kp_diag: [6.0, 6.0, 8.0]          # [1/s^2]
      kv_diag: [4.0, 4.0, 5.0]          # [1/s]
      ki_diag: [1.0, 1.0, 2.0]          # [1/s^3]: absorbs a mass or thrust-calibration error
      integral_max_mps2: 4.0            # a 40 % thrust shortfall (mass, calibration)
      integral_zone_m: [0.1, 0.1, 0.5]  # x/y: a 1 m step does not wind it up; z: a 30 % mass error does wind it
      tilt_max_rad: 1.2
      thrust_min_n: 0.5
      thrust_max_n: 10.5                # of 4 x 3.105 N: ~15 % kept for torque
      short_way_hysteresis: 0.05
      attitude_construction: heading    # heading (Lee et al.) | tilt_yaw (no yaw torque on fast circles)
      angular_feedforward: false        # true: tau += J dOmega_d/dt + Omega_d x J Omega_d (the reference's snap)
      predictor:                        # delay compensation (quad_sosm_control/predictor.py); off: as before
        enabled: false
        mocap_latency_s: 0.010          # capture -> controller
        link_latency_s: 0.0             # controller -> vehicle (radio), one way
        act_time_s: 0.0
        horizon_max_s: 0.06
        step_s: 0.0025
        model_inertia_flu_kgm2: [2.098e-3, -6.3577538e-5, 2.002648e-6, -6.3577538e-5, 2.102e-3, 2.86186e-7,
                                 2.002648e-6, 2.86186e-7, 4.068e-3]
        motor_time_constant_s: 0.03
        motor_lead_gain_max: 1.0        # 1: no lead
        disturbance_observer: false     # estimate the acceleration the model misses (mass error, wind)
        disturbance_tau_s: 0.1
        disturbance_max_mps2: 5.0
        thrust_efficiency_tau_s: 0.5
        thrust_efficiency_bound: 1.5
    supervisor:
      arm_mocap_max_age_s: 0.1
      ground_height_m: 0.0
      takeoff_height_m: 1.0
      takeoff_speed_mps: 0.5
      takeoff_tolerance_m: 0.05
      landing_speed_mps: 0.4
      landing_target_below_m: 0.2
      landed_height_m: 0.05
      landed_speed_mps: 0.1
      landed_hold_s: 0.5
      level_after_s: 0.1                # stage 1: level and hold
      descend_after_s: 0.5              # stage 2: controlled descent
      motors_off_after_s: 2.5           # stage 3: motors off
      descent_accel_mps2: 1.0
      thrust_min_n: 0.0
      thrust_max_n: 12.0
      torque_max_nm: [0.5, 0.5, 0.1]
    trajectory:
      type: none                        # none | hover | waypoints | circle | helix | paper_loop
      hover_enu_m: [0.0, 0.0, 1.0]
      waypoints_enu_m: [1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]
      waypoint_hold_s: 4.0
      circle_center_enu_m: [0.0, 0.0, 1.0]
      circle_radius_m: 0.5
      circle_period_s: 10.0
      circle_revolutions: 1.0
      helix_climb_mps: 0.05
      takeoff_landing_profile: ramp       # ramp: constant speed | smooth: acceleration continuous
      takeoff_landing_accel_mps2: 1.0
      setpoint_profile: step            # step: command_pose jumps | smooth: flown to along a smooth ramp
      setpoint_speed_mps: 1.0
      setpoint_accel_mps2: 2.0
      paper_loop:
        rise_height_m: 10.0
        loop_start_s: 14.0
        loop_rate_hz: 5.0
        loop_count: 4
        loop_axis: x
        recover_height_m: 6.0
