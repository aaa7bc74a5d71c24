"""Bridge from the controller's body wrench to the vehicle's motors over MAVLink 2.

Core modules (no ROS imports): ``mixer`` (+ and x frames, saturation policy), ``thrust_map``
(thrust <-> PWM µs), ``mavlink_link`` (MAVLink 2 over serial/UDP, signing verified before the
timestamp advances, link statistics, key files), ``bridge`` (what the node does: newest command
only, stale commands never sent, arming by acknowledged COMMAND_LONG), ``shaper`` (a link emulator
for tests and demos, its own program). The ROS node is ``bridge_node``.
"""
