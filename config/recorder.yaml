# The flight recorder (node quad_recorder): rosbag2, as `ros2 bag record` writes it.
quad_recorder:
  ros__parameters:
    bag_path: "flights/%Y%m%d_%H%M%S"   # a new directory; an existing one is refused (quadfly fly: DIR/bag)
    storage: mcap                 # mcap (Jazzy's default) | sqlite3
    compression: none             # none | zstd | lz4 (MCAP chunks)
    topics: all                   # 'all', or topic names: "/command_wrench /vrpn_mocap/quad/pose ..."
    exclude_regex: ""             # e.g. "^/parameter_events$"
    discovery_period_s: 0.2       # new topics are picked up within this
    split_max_duration_s: 0.0     # a new storage file every N s of log time (0: one file)
    split_max_bytes: 0            # ... or at N bytes (0: no limit)
    flush_period_s: 0.2           # MCAP: the open chunk goes to disk this often (polled every 0.1 s); a kill -9 loses about this
    fsync: false                  # true: also survive a power cut (costs an fsync per flush)
    queue_depth: 1000             # per-topic subscription history: a busy recorder drops nothing
    progress_period_s: 0.02       # ~/progress: how far the bag has got (a lockstep sim waits for it: no loss)
    take_period_s: 0.02           # all queues in one pass at each /clock and every 20 ms (wall): no wake-up per message (0: one per message)
