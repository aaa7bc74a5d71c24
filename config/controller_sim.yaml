# Overrides for a controller that flies the simulator without a bridge (quadfly fly without --hil, in
# lockstep or real time): there is no vehicle link to check. Use after the controller file (later files
# win): --params-file config/controller_flight_75hz.yaml --params-file config/controller_sim.yaml.
# Never for a real vehicle or HIL: there the bridge's vehicle_state (stage heartbeat, ARM acknowledged,
# battery, kill latch) is part of the arming and take-off interlocks.
sosm_controller:
  ros__parameters:
    safety:
      require_vehicle_link: false
