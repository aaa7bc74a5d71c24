# quadfly gains certify: Monte Carlo certification of a controller file on the batched engine.
# Each flight i has the seed first_seed + i. From its seed alone come its scenario (the enabled ones in
# the order below, seed modulo their count), every input drawn from the distributions (numpy PCG64 of
# the seed) and its motion-capture noise (the simulator's random.Random(seed)), so
# `quadfly gains certify --controller F --replay SEED --out DIR` flies it again, alone.
# The world around the draws is the simulator's params files (--sim, default paper_vehicle.yaml +
# sim_flight.yaml); the harness is `quadfly bench control`'s: the controller once per released mocap
# sample, the bridge's priority mixer with the vehicle's calibrated (nominal) geometry.
quadfly_gains_certify:
  ros__parameters:
    first_seed: 1
    settle_s: 2.0                     # hover at the start point before the scenario starts
    flight_s: 10.0                    # whole flight, settle included (the issue's target: 10^4 of 10 s)
    start_enu_m: [0.0, 0.0, 1.0]
    hold_command_timeout_s: 1.0       # the vehicle holds the last command this long (dropouts are flown through)
    crash_error_m: 2.0                # a position error beyond this, ground contact, or a non-finite command: crashed
    chunk_flights: 250                # flights per task of the process pool / Dask cluster
    worst_plotted: 6                  # worst flights re-flown with their trajectories for worst.png
    scenarios:                        # pass: not crashed, RMS and max of the error after score_from_s within limits
      hover:
        enabled: true
        score_from_s: 2.0
        pass_rms_m: 0.05
        pass_max_m: 0.15
      step:                           # 1 m in x at t = 0, scored once it should have settled
        enabled: true
        step_m: [1.0, 0.0, 0.0]
        score_from_s: 3.0
        pass_rms_m: 0.05
        pass_max_m: 0.15
      circle:                         # ramped in over one period, which is not scored
        enabled: true
        radius_m: 0.5
        freq_hz: 0.3
        climb_mps: 0.0
        score_from_s: 3.3333333333333335
        pass_rms_m: 0.1
        pass_max_m: 0.25
      figure_eight:
        enabled: true
        radius_m: 0.75
        freq_hz: 0.2
        score_from_s: 5.0
        pass_rms_m: 0.1
        pass_max_m: 0.25
    distributions:                    # each [lo, hi]: uniform (lo = hi fixes it); drawn per flight
      mass_factor: [0.9, 1.15]        # true mass over the vehicle file's (the controller keeps its own): battery, payload
      inertia_factor: [0.85, 1.2]     # true inertia tensor over the vehicle file's
      com_offset_m: [0.0, 0.005]      # centre of mass off the motors' centre in body x-y, direction uniform;
                                      #   the mixer keeps the calibrated geometry
      motor_time_constant_s: [0.02, 0.045]
      thrust_map_error: [-0.02, 0.02] # per motor: thrust made per thrust commanded, minus 1
      latency_s: [0.005, 0.03]        # motion capture (and radio) latency
      jitter_s: [0.0, 0.003]          # standard deviation of extra latency (half-normal, 3σ cap)
      dropout_probability: [0.0, 0.05]
      noise_factor: [0.5, 2.0]        # times every noise of the world's mocap (position, attitude, velocity, rate)
      rate_hz: [60.0, 120.0]          # motion-capture rate = controller rate (one step per sample)
