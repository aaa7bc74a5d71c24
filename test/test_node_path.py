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


LAG_CODE = """
import json, sys
import rclpy
from rclpy.time import Time
rclpy.init(args=sys.argv)
from quad_common import cdr
from quad_sosm_control.controller_node import ControllerNode
n = ControllerNode()
clk = n.get_clock()
assert n._sim_time and clk.ros_time_is_active
for clock_s, stamp_s in json.loads(sys.argv[1]):
    clk.set_ros_time_override(Time(nanoseconds=round(clock_s * 1e9), clock_type=clk.clock_type))
    sec, ns = divmod(round(stamp_s * 1e9), 1_000_000_000)
    n._poses([(cdr.encode_stamped(sec, ns, "world", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)), None)])
print(json.dumps([e for e in json.loads(n.input_log.take())["e"] if e[0] == "p"]))
n.destroy_node()
rclpy.try_shutdown()
"""


def test_in_simulated_time_a_pose_is_received_no_earlier_than_its_stamp():
    """A lockstep sim's /clock can reach the controller after the pose of its step (Fast DDS delivers the
    topics independently; 150 ms simulated behind, once, beside a second suite, which tripped the 0.1 s
    mocap watchdog). A pose's receive time is then its stamp, never more than supervisor.level_after_s
    (0.1 s here) past the clock. The ROS clock column stays the clock."""
    # (clock, stamp) in s: on time; the clock 10 ms and 150 ms behind; a stamp 0.4 s ahead (capped at
    # 0.1 s); the clock ahead of a stamp (receipt after the stamp: the clock is the receive time)
    cases = [(10.0, 10.0), (10.0, 10.01), (10.0, 10.15), (10.2, 10.6), (11.0, 10.9)]
    files = [CONFIG / "controller_flight_75hz.yaml", CONFIG / "controller_sim.yaml"]
    argv = [sys.executable, "-c", LAG_CODE, json.dumps(cases), "--ros-args", "-p", "use_sim_time:=true"] + \
        [a for f in files for a in ("--params-file", str(f))]
    out = subprocess.run(argv, env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    logged = json.loads(out.stdout.strip().splitlines()[-1])
    # hand-derived: rx = clock + min(max(0, stamp - clock), 0.1 s); the ROS clock is the clock
    expect_rx_s = [10.0, 10.01, 10.1, 10.3, 11.0]
    assert [e[1] for e in logged] == [round(s * 1e9) for _, s in cases]
    assert [e[2] for e in logged] == [round(s * 1e9) for s in expect_rx_s]
    assert [e[3] for e in logged] == [round(c * 1e9) for c, _ in cases]
