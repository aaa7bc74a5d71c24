"""Bridge from the controller's body wrench to the vehicle's motors over MAVLink 2.

Core modules to come (no ROS imports): mixer (+ and x frames, saturation policy), thrust map
(thrust <-> PWM µs), MAVLink encoding/signing over serial or UDP, link statistics, failsafe.
The ROS node will be ``bridge_node``.
"""
