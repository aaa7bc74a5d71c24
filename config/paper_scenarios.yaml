# The paper's two simulations (Sec. III-B and III-C), run offline by `quadfly paper ...`.
# Section name: quadfly_paper (not a ROS node; the file keeps the params-file format).
quadfly_paper:
  ros__parameters:
    control_rate_hz: 1000.0   # the paper's gains need ~1 kHz (docs/paper-notes.md)
    regulation:
      # Sec. III-B: from rest on the ground at the origin to (0.1, 0.1, 0.5) m, level.
      target_enu_m: [0.1, 0.1, 0.5]
      duration_s: 20.0
    loop:
      # Sec. III-C: rise to 10 m in 14 s, position control off, 4 loops at 5 Hz (0.8 s), then
      # level and regulated at 6 m above the start point.
      rise_height_m: 10.0
      loop_start_s: 14.0
      loop_rate_hz: 5.0
      loop_count: 4
      loop_axis: x
      recover_height_m: 6.0
      duration_s: 40.0
