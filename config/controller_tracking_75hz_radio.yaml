# The controller node (sosm_controller) in TRACKING mode for a ground-station loop with a radio: motion
# capture at 75 Hz with 10 ms latency, a SiK/XBee link at 57 600 baud (25 +- 5 ms one way, 1 % loss),
# motors with a 30 ms lag. The tracking law (docs/tracking-mode.md) acts on the state predicted for the
# instant its command takes effect (tracking.predictor: the delays, the vehicle model, the motor lead,
# the disturbance observer), with the tilt-then-yaw attitude and the snap fed forward. Check it with
#   ./quadfly gains check --controller config/controller_tracking_75hz_radio.yaml --rate 75 --latency 0.01 --link-latency 0.025 --motor-lag 0.03
#   measured: spectral radius 0.974, least damping 0.19, delay margin 32 ms
# (test_margins checks these). Requires the twist's angular velocity in the world frame (vrpn_mocap's).
sosm_controller:
  ros__parameters:
    rigid_body: quad
    watchdog_period_s: 0.01
    diagnostics_period_s: 1.0
    publish_internal_signals: true
    mode: tracking                      # paper: eqs. 38/44 as written | tracking: docs/tracking-mode.md
    input:
      world_frame_id: world
      velocity_source: auto             # twist | pose_difference | auto: pose differences until a twist arrives
      twist_angular_frame: world        # as vrpn_mocap publishes it (world | body)
      pair_tolerance_s: 0.002
      velocity_filter_tau_s: 0.02
      max_quaternion_norm_error: 0.05
      max_sample_gap_s: 0.1
      pending_depth: 5                  # poses/twists waiting for their partner (vrpn_mocap: KEEP_LAST 5)
      min_difference_interval_s: 0.002  # pose differences over at least this (driver bursts: µs apart)
      max_stamp_offset_s: 0.5           # |stamp - local clock - offset| above this: rejected (stamp_offset)
      estimate_stamp_offset: false      # true: remove a constant offset (vrpn_mocap use_vrpn_timestamps)
      stamp_offset_window: 32           # offset estimate: median of the last 32 poses
      arena_min_enu_m: [-30.0, -30.0, -2.0]   # what the mocap volume can report (not the geofence)
      arena_max_enu_m: [30.0, 30.0, 30.0]
      max_speed_mps: 20.0               # faster: implausible (twist or pose difference)
      max_angular_rate_rps: 100.0       # implausible beyond: a tumbling vehicle must still be seen (a 1 N·m flip passes 45 rad/s in 0.15 s; the crash detector trips at 10)
      max_jump_m: 0.1                   # position step beyond this + max_speed_mps x interval: implausible
    gains:
      kd_diag: [0.05, 0.05, 0.075]      # K_d [N m s/rad]: K_d T/J ~ 0.3 at 75 Hz; the delay the predictor takes out allows it
      gamma_diag: [0.001, 0.001, 0.001]
      alpha: 17.0                       # 20 flies the 1 Hz circle 0.5 cm closer, but leaves 27 ms of delay margin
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
    tracking:
      kp_diag: [16.0, 16.0, 20.8]       # [1/s^2]: a 1 N gust within 3 cm RMS, the 1 m step settled in 1.4 s
      kv_diag: [7.0, 7.0, 8.75]         # [1/s]
      ki_diag: [1.0, 1.0, 2.0]          # [1/s^3]: absorbs a mass or thrust-calibration error
      integral_max_mps2: 4.0            # a 40 % thrust shortfall (mass, calibration)
      integral_zone_m: [0.1, 0.1, 0.5]  # x/y: a 1 m step does not wind it up; z: a 30 % mass error does wind it
      tilt_max_rad: 1.2
      thrust_min_n: 0.5
      thrust_max_n: 10.5                # of 4 x 3.105 N: ~15 % kept for torque
      short_way_hysteresis: 0.05
      attitude_construction: tilt_yaw   # heading (Lee et al.) | tilt_yaw (no yaw torque on fast circles)
      angular_feedforward: true         # true: tau += J dOmega_d/dt + Omega_d x J Omega_d (the reference's snap)
      predictor:                        # delay compensation (quad_sosm_control/predictor.py); off: as before
        enabled: true
        mocap_latency_s: 0.010          # capture -> controller
        link_latency_s: 0.025           # controller -> vehicle (radio), one way
        use_measured_link_latency: true  # the bridge's TIMESYNC measurement replaces it when it reports one
        act_time_s: 0.0
        horizon_max_s: 0.06
        step_s: 0.0025
        model_inertia_flu_kgm2: [2.098e-3, -6.3577538e-5, 2.002648e-6, -6.3577538e-5, 2.102e-3, 2.86186e-7,
                                 2.002648e-6, 2.86186e-7, 4.068e-3]
        motor_time_constant_s: 0.03
        motor_lead_gain_max: 2.0        # 1: no lead
        disturbance_observer: true      # estimate the acceleration the model misses (mass error, wind)
        disturbance_tau_s: 0.12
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
    # Safety layer (quad_sosm_control/safety.py; README "Flight states, failsafe and safety").
    safety:
      require_vehicle_link: true        # real vehicle and HIL: the bridge's vehicle_state must agree (controller_sim.yaml: false)
      require_preflight: false           # quadfly flight --real sets it true: arming waits for its preflight report
      vehicle_state_max_age_s: 0.5      # the bridge publishes it at 10 Hz
      stage_heartbeat_max_age_s: 2.5    # the stage beats at 1 Hz
      battery_min_v: 10.5               # 3S LiPo, 3.5 V a cell (checked only when the stage reports it)
      arena_min_enu_m: [-2.0, -2.0, -0.3]   # soft geofence, REP 103 world: setpoints outside are refused,
      arena_max_enu_m: [2.0, 2.0, 2.5]      #   a vehicle that crosses it holds at the boundary
      fence_land_margin_m: 0.3          # this far beyond it: land
      fence_off_margin_m: 0.6           # this far beyond it: motors off
      fence_rearm_m: 0.05
      arm_tilt_max_rad: 0.26            # 15 deg
      takeoff_abort_s: 2.0              # not 5 cm up 2 s after take-off began: motors off
      touchdown_thrust_fraction: 0.95   # touchdown: below 95 % of the hover thrust, still, reference below
      hover_thrust_tau_s: 2.0           # hover thrust: the commanded thrust in FLYING, filtered
      crash_tilt_max_rad: 1.3           # 74 deg for 0.3 s (above tracking.tilt_max_rad 1.2)
      crash_tilt_hold_s: 0.3
      crash_rate_max_rps: 10.0          # for 0.1 s
      crash_rate_hold_s: 0.1
      crash_lying_hold_s: 1.0           # tilted > arm_tilt_max_rad, slower than landed_speed_mps, for 1 s
      impact_decel_mps2: 50.0           # above thrust_max_n / m + g = 38 m/s^2, ...
      impact_window_s: 0.02             # ... over 20 ms or more (1 m/s lost; mocap noise: ~0.02 m/s)
      impact_speed_min_mps: 1.0         # a landing touches down at 0.4 m/s
      acrobatics: false                 # true to fly trajectory.type paper_loop (flips)
      acrobatics_recovery_s: 1.0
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
      takeoff_landing_profile: smooth      # ramp: constant speed | smooth: acceleration continuous
      takeoff_landing_accel_mps2: 1.0
      setpoint_profile: smooth          # step: command_pose jumps | smooth: flown to along a smooth ramp
      setpoint_speed_mps: 1.0
      setpoint_accel_mps2: 2.0
      paper_loop:
        rise_height_m: 10.0
        loop_start_s: 14.0
        loop_rate_hz: 5.0
        loop_count: 4
        loop_axis: x
        recover_height_m: 6.0
