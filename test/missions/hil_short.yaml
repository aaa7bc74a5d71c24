# A short mission for the hardware-in-the-loop tests (real time): take-off, hover, two waypoints,
# half a slow circle, land.
quadfly_mission:
  ros__parameters:
    takeoff_height_m: 1.0
    hover_s: 3.0
    waypoints_enu_m: [0.5, 0.0, 1.0,  0.0, 0.0, 1.0]
    waypoint_hold_s: 5.0
    circle_center_enu_m: [0.0, 0.0, 1.0]
    circle_radius_m: 0.3
    circle_period_s: 8.0
    circle_revolutions: 0.5
    circle_sample_hz: 20.0
    transfer_hold_s: 3.0
    step_timeout_s: 20.0
    settled_tolerance_m: 0.2
    hover_tolerance_m: 0.25      # paper mode holds ~0.11 m off in HIL (the bridge's 1 % calibration error)
    circle_tolerance_m: 0.45
    crash_tilt_deg: 60.0
