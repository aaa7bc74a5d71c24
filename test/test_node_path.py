"""The controller's wait set (docs/design.md, "The node path"): only the loop's mocap inputs and its
command carry rclpy's QoS-event handlers; every other publisher and subscription is created quiet.
Built in a child process (its own rclpy context and domain); no DDS traffic, no timing."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from ros_helpers import new_domain_id, ros_env

CONFIG = Path(__file__).resolve().parents[1] / "config"

CODE = """
import json, sys
import rclpy
rclpy.init(args=sys.argv)
from quad_sosm_control.controller_node import ControllerNode
n = ControllerNode()
print(json.dumps({e.topic_name: len(e.event_handlers) for e in list(n.publishers) + list(n.subscriptions)}))
n.destroy_node()
rclpy.try_shutdown()
"""


def test_only_the_loops_inputs_and_command_carry_qos_event_handlers():
    files = [CONFIG / "controller_flight_75hz.yaml", CONFIG / "controller_sim.yaml"]
    argv = [sys.executable, "-c", CODE, "--ros-args"] + [a for f in files for a in ("--params-file", str(f))]
    out = subprocess.run(argv, env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    handlers = json.loads(out.stdout.strip().splitlines()[-1])
    loud = {t for t, n in handlers.items() if n}
    # rclpy's own /parameter_events publisher is not ours to configure.
    assert loud == {"/vrpn_mocap/quad/pose", "/vrpn_mocap/quad/twist", "/command_wrench", "/parameter_events"}
    # The quiet ones are all there (the internal signals are on in this file): nothing was dropped.
    assert {"/flight_state", "/diagnostics", "/sosm_controller/input_log", "/sosm_controller/s_q",
            "/command_pose", "/vehicle_state"} <= set(handlers) - loud
