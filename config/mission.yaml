# The standard mission flown by `quadfly fly` (section quadfly_mission, read by the orchestrator).
quadfly_mission:
  ros__parameters:
    takeoff_height_m: 1.0       # must match sosm_controller supervisor.takeoff_height_m
    hover_s: 4.0
    waypoints_enu_m: [1.0, 0.0, 1.0,  1.0, 1.0, 1.0,  0.0, 1.0, 1.0,  0.0, 0.0, 1.0]
    waypoint_hold_s: 6.0
    circle_center_enu_m: [0.0, 0.0, 1.0]
    circle_radius_m: 0.5
    circle_period_s: 12.0       # slow: 0.26 m/s; eq. 38 regulates, it does not track without lag
    circle_revolutions: 1.0
    circle_sample_hz: 20.0
    transfer_hold_s: 5.0
    step_timeout_s: 20.0
    settled_tolerance_m: 0.1     # a waypoint is reached within this at the end of its hold; landed too
    hover_tolerance_m: 0.15      # largest hover error (tracking mode overshoots the take-off ramp: 9 cm)
    circle_tolerance_m: 0.35     # largest circle error: paper mode lags by ~0.27 m (eq. 38); tracking ~3 cm
    crash_tilt_deg: 60.0         # ground-truth tilt beyond this is a crash: emergency_stop, mission failed
