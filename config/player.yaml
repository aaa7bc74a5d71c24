# Timed replay of a bag onto the graph (node quad_player): give bag_path with -p bag_path:=DIR.
quad_player:
  ros__parameters:
    bag_path: ""                  # required: -p bag_path:=flights/20261212_101500
    rate: 1.0                     # 2.0: twice as fast
    start_offset_s: 0.0           # skip this much of the beginning
    topics: all                   # or "/command_wrench /vrpn_mocap/quad/pose"
    remap: ""                     # "/command_wrench:=/replayed/command_wrench ..."
    loop: false
    publish_clock: false          # true: /clock with bag time (run the other nodes with use_sim_time)
    clock_period_s: 0.01          # /clock also between messages, every 10 ms
    start_delay_s: 1.0            # wall time for subscribers to match before the first message
    exit_at_end: true
    qos_depth: 0                  # publishers' history: 0 = as recorded (else rosbag2's 10); deeper for slow subscribers
