# quadfly flight --real: the preflight's own limits (the controller's interlocks are in its own file).
quadfly_flight:
  ros__parameters:
    settle_s: 3.0                # after the nodes are up: mocap rate and the first TIMESYNC answers
    timeout_s: 60.0              # the preflight gives up after this (a report is written either way)
    mocap_rate_min_hz: 60.0      # the controller runs at the mocap rate; its gains are for 75 Hz
    link_rtt_p95_max_s: 0.2      # an XBee at 57 600 baud measures ~30-60 ms (docs/real-flight.md)
    link_loss_max: 0.05          # TIMESYNC loss over the window
    link_answers_min: 2          # TIMESYNC answers before the link is judged (one a second)
