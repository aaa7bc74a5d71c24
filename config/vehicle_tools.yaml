# Settings of the vehicle bench tools (`quadfly calibrate thrust`, `quadfly motor-test`, `quadfly link probe`).
quadfly_calibrate:
  ros__parameters:
    zero_thrust_n: 0.01          # the stand's noise floor: readings at or below are "no thrust"
    min_points_per_motor: 8
    max_rms_residual_n: 0.05     # a fit worse than this is refused
    min_voltage_span_v: 0.3      # the voltage exponent is fitted only from readings spanning this
    voltage_exponent_max: 4.0
    max_voltage_pulse_correlation: 0.9   # one sweep on a sagging battery cannot give k: sweep at several levels
quadfly_motor_test:
  ros__parameters:
    max_pulse_us: 1300.0         # props off; a motor at 1300 µs spins clearly, and no higher
    max_duration_s: 10.0
    frame_rate_hz: 50.0
    pause_s: 1.0
    heartbeat_timeout_s: 5.0
quadfly_link_probe:
  ros__parameters:
    count: 100                   # TIMESYNC exchanges
    interval_s: 0.1              # 120 B per exchange: 2 % of 57 600 baud at 10 Hz
    timeout_s: 1.0               # unanswered within this: lost
    mocap_latency_s: 0.01        # the motion capture's own latency (its server's figure)
    motor_lag_s: 0.03            # motor time constant for the gains check line (docs/flight-gains.md)
    rate_hz: 75.0                # controller rate = motion-capture rate
quadfly_teleop:
  ros__parameters:
    refresh_hz: 10.0             # screen redraws a second
    service_timeout_s: 0.5       # a service not answered within this: NOT RESPONDING
    controller_silent_s: 2.5     # the controller's /diagnostics come at 1 Hz
    mocap_stale_s: 0.1           # the controller's own arming limit (supervisor.arm_mocap_max_age_s)
