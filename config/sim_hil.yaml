# Hardware in the loop: the simulator in real time, its motors driven by the emulated onboard PWM
# stage over MAVLink. Use after paper_vehicle.yaml and sim_flight.yaml (later files win).
# quadfly fly --hil sets the link addresses, devices and the key file with -p.
quad_sim:
  ros__parameters:
    mode: realtime
    actuator_input: mavlink
    stage_link:
      require_signed: true
