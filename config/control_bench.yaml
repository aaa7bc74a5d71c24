# quadfly bench control: scenarios and the baseline controllers' gains. The SOSM gain sets come from
# their own params files (paper mode: controller_flight_75hz.yaml; tracking mode:
# controller_tracking_75hz.yaml). The world is config/paper_vehicle.yaml + config/sim_flight.yaml
# (thrust-to-weight 3, motor lag 30 ms, mocap 75 Hz / 10 ms / noise) with the overrides below.
quadfly_bench_control:
  ros__parameters:
    seeds: [1, 2, 3]                  # motion-capture noise seeds per scenario
    settle_s: 2.0                     # hover at the start point before each scenario
    hold_command_timeout_s: 1.0       # the vehicle holds the last command this long (a 100 ms dropout is flown through)
    start_enu_m: [0.0, 0.0, 1.0]
    step_m: [1.0, 0.0, 0.0]
    step_duration_s: 5.0
    circle_radius_m: 0.5
    circle_periods: 4.0               # the first (ramp-in) period is not scored
    helix_freq_hz: 0.3
    helix_climb_mps: 0.2
    figure_eight_radius_m: 0.75
    figure_eight_freq_hz: 0.2
    loop_start_height_m: 10.0         # the paper's loop (Sec. III-C): 4 loops at 5 Hz about body x,
    loop_recover_height_m: 6.0        #   then recover at 6 m
    loop_after_s: 6.0                 # flown after the loops
    robust_mass_factor: 1.3
    robust_inertia_factor: 1.5
    robust_gust_n: [1.0, 0.0, 0.0]    # 1 N along x for 1 s, at 1.5 periods into the 0.3 Hz circle
    robust_gust_duration_s: 1.0
    robust_dropout_s: 0.1             # one 100 ms outage at 2 periods, plus 2 % random dropouts
    robust_dropout_probability: 0.02
    link_latency_s: 0.025             # the realistic world's radio (SiK/XBee at 57 600 baud): 25 ms one way,
    link_jitter_s: 0.005              #   +- 5 ms (uniform), in order,
    link_loss: 0.01                   #   1 % of the commands lost (the ideal_10ms world has no radio)
    horizon_bounds_s: [0.0, 0.02, 0.03, 0.06]   # the compensated set's horizon cut to these (0.06: not cut)
    crash_error_m: 2.0                # a position error beyond this (or ground contact, or a non-finite
                                      # command) is a crash

lee_se3:
  ros__parameters:
    mass_kg: 0.422                    # the true vehicle (robustness cases change the vehicle, not these)
    gravity_mps2: 9.81
    inertia_flu_kgm2: [2.098e-3, -6.3577538e-5, 2.002648e-6, -6.3577538e-5, 2.102e-3, 2.86186e-7,
                       2.002648e-6, 2.86186e-7, 4.068e-3]
    kx: [6.0, 6.0, 8.0]
    kv: [4.0, 4.0, 5.0]
    kr_rad_s2: [150.0, 150.0, 60.0]   # K_R = this x J: ω_n ≈ 12 rad/s, what 75 Hz + 40 ms of lag allow
    kw_rad_s: [18.0, 18.0, 12.0]
    tilt_max_rad: 1.2
    thrust_max_n: 12.42
    attitude_construction: heading    # heading | tilt_yaw
    angular_feedforward: false        # Ω̇_d = 0, as RotorPy

cascaded_pid:
  ros__parameters:
    mass_kg: 0.422
    gravity_mps2: 9.81
    pos_p: [1.8, 1.8, 2.0]            # tuned on this world by a small grid (pos_p, vel_p, vel_i, att_p):
    vel_p: [6.0, 6.0, 5.0]            #   step 0.5 % / 1.6 s, 0.3 Hz circle 2.4 cm
    vel_i: [0.5, 0.5, 2.0]
    vel_d: [0.0, 0.0, 0.0]
    vel_i_max_mps2: 3.0
    att_p: [10.0, 10.0, 3.0]
    rate_p: [0.035, 0.035, 0.04]
    rate_i: [0.05, 0.05, 0.05]
    rate_d: [0.0, 0.0, 0.0]
    rate_i_max_nm: 0.1
    rate_max_rps: [35.0, 35.0, 10.0]
    tilt_max_rad: 1.2
    thrust_max_n: 12.42
    attitude_construction: heading

lee_se3_pred:
  ros__parameters:
    mass_kg: 0.422                    # the true vehicle (robustness cases change the vehicle, not these)
    gravity_mps2: 9.81
    inertia_flu_kgm2: [2.098e-3, -6.3577538e-5, 2.002648e-6, -6.3577538e-5, 2.102e-3, 2.86186e-7,
                       2.002648e-6, 2.86186e-7, 4.068e-3]
    kx: [16.0, 16.0, 20.8]            # the compensated SOSM set's position gains; with the predictor taking the delay
    kv: [7.0, 7.0, 8.75]              #   out; k_R, k_W = 300, 25 fly the 1 Hz circle in 1.7 cm but crash with 30 ms more
    kr_rad_s2: [150.0, 150.0, 60.0]
    kw_rad_s: [18.0, 18.0, 12.0]
    tilt_max_rad: 1.2
    thrust_max_n: 12.42
    attitude_construction: tilt_yaw   # as the compensated tracking set
    angular_feedforward: true

cascaded_pid_pred:
  ros__parameters:
    mass_kg: 0.422
    gravity_mps2: 9.81
    pos_p: [1.8, 1.8, 2.0]            # tuned on this world by a small grid (pos_p, vel_p, vel_i, att_p):
    vel_p: [6.0, 6.0, 5.0]            #   step 0.5 % / 1.6 s, 0.3 Hz circle 2.4 cm
    vel_i: [0.5, 0.5, 2.0]
    vel_d: [0.0, 0.0, 0.0]
    vel_i_max_mps2: 3.0
    att_p: [10.0, 10.0, 3.0]
    rate_p: [0.035, 0.035, 0.04]
    rate_i: [0.05, 0.05, 0.05]
    rate_d: [0.0, 0.0, 0.0]
    rate_i_max_nm: 0.1
    rate_max_rps: [35.0, 35.0, 10.0]
    tilt_max_rad: 1.2
    thrust_max_n: 12.42
    attitude_construction: tilt_yaw
