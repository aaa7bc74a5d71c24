"""The controller's mocap hot path (docs/design.md, "The mocap hot path"), switched on as it is for measuring
(QUAD_SOSM_MOCAP_THREAD=1; off by default): the pose and twist are served by
a thread of their own (quad_common.hot_path_node), never by the main executor; a pose yields a command from that
thread; SIGINT/SIGTERM end the node cleanly (as it runs by default). Each case in a child process (its own rclpy
context and domain). No timing assertion: the waits are generous bounds for a loaded host, not figures."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quad_bringup.processes import executable
from ros_helpers import new_domain_id, ros_env, wait_exit

pytestmark = pytest.mark.timeout(180)
CONFIG = Path(__file__).resolve().parents[1] / "config"
FILES = [CONFIG / "controller_flight_75hz.yaml", CONFIG / "controller_sim.yaml"]

CODE = """
import json, sys, threading, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from std_srvs.srv import Trigger
from quad_common.ros_node import MOCAP_QOS
rclpy.init(args=sys.argv)
from quad_sosm_control.controller_node import ControllerNode
n = ControllerNode()
ex = SingleThreadedExecutor()
ex.add_node(n)
probe = Node("hot_path_probe")
ex.add_node(probe)
# What the executor's wait set takes from the controller: the filter of Executor._wait_for_ready_callbacks.
served = sorted(s.topic_name for s in n.subscriptions if ex.can_execute(s))
events = sorted(w.event_type.name if hasattr(w, "event_type") else type(w).__name__
                for s in n.hot.subscriptions for w in s.event_handlers if ex.can_execute(w))
cmds = []
probe.create_subscription(WrenchStamped, "command_wrench", lambda m: cmds.append(m), 50)
pub_p = probe.create_publisher(PoseStamped, "/vrpn_mocap/quad/pose", MOCAP_QOS)
pub_t = probe.create_publisher(TwistStamped, "/vrpn_mocap/quad/twist", MOCAP_QOS)
sent = []
def send():
    p = PoseStamped(); p.header.stamp = probe.get_clock().now().to_msg(); p.header.frame_id = "world"
    p.pose.orientation.w = 1.0
    t = TwistStamped(); t.header = p.header
    sent.append((p.header.stamp.sec, p.header.stamp.nanosec))
    pub_p.publish(p); pub_t.publish(t)
probe.create_timer(1 / 75, send)
answers = {}
for name in ("arm", "takeoff"):
    cli = probe.create_client(Trigger, name)
    end = time.monotonic() + 60
    while not cli.service_is_ready() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    while True:     # arming waits for fresh mocap (the hot path's poses)
        fut = cli.call_async(Trigger.Request())
        while not fut.done() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        answers[name] = fut.result().success if fut.done() else None
        if answers[name] or time.monotonic() > end:
            break
        for _ in range(10):
            ex.spin_once(timeout_sec=0.05)
cmds.clear()
end = time.monotonic() + 60
def n_matched():
    s = set(sent)
    return sum((m.header.stamp.sec, m.header.stamp.nanosec) in s for m in cmds)
while n_matched() < 20 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
matched = n_matched()
out = dict(served=served, events=events, answers=answers, commands=len(cmds), matched=matched,
           poses=n.core.input.counters.poses, twists=n.core.input.counters.twists,
           hot_thread=n.hot.thread_id, main_thread=threading.main_thread().ident, wakes=n.hot.wakes,
           running=n.hot.running)
ex.remove_node(n)
n.destroy_node()
out["running_after_destroy"] = n.hot.running
print(json.dumps(out))
rclpy.try_shutdown()
"""


def test_the_hot_path_serves_the_mocap_and_the_main_executor_never_sees_it():
    argv = [sys.executable, "-c", CODE, "--ros-args"] + [a for f in FILES for a in ("--params-file", str(f))]
    out = subprocess.run(argv, env=dict(ros_env(new_domain_id()), QUAD_SOSM_MOCAP_THREAD="1"), capture_output=True,
                         text=True, timeout=150)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    # The executor waits on the setpoints and the vehicle state, not on the mocap inputs ...
    assert "/vrpn_mocap/quad/pose" not in r["served"] and "/vrpn_mocap/quad/twist" not in r["served"]
    assert {"/command_pose", "/command_trajectory", "/vehicle_state"} <= set(r["served"])
    # ... but still on their QoS-event handlers (the incompatible-QoS warnings): two per input.
    assert len(r["events"]) == 4, r["events"]
    assert r["answers"] == {"arm": True, "takeoff": True}, r
    # Commands carrying the probe's stamps (the pose's answers), computed on the hot-path thread, not the
    # main thread. Not every command: the watchdog's own (a late pose on a busy host) carry its stamps.
    assert r["matched"] >= 20, r
    assert r["poses"] > 0 and r["twists"] > 0 and r["wakes"] > 0, r
    assert r["hot_thread"] is not None and r["hot_thread"] != r["main_thread"], r
    assert r["running"] and not r["running_after_destroy"], r
    assert "Traceback" not in out.stderr, out.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_the_controller_cleanly(sig):
    """As it runs by default (the mocap pass on the executor). With the thread on (QUAD_SOSM_MOCAP_THREAD=1,
    for measuring) a SIGINT under load once aborted in C++ ("terminate called without an active
    exception", exit -6): a known defect of that mode (docs/design.md, "The node path")."""
    domain = new_domain_id()
    p = subprocess.Popen([executable("sosm_controller"), "--ros-args"]
                         + [a for f in FILES for a in ("--params-file", str(f))],
                         env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Up once it logged its start line (the hot path starts at the end of the constructor).
        end = time.monotonic() + 90
        seen = ""
        while "up:" not in seen and time.monotonic() < end and p.poll() is None:
            line = p.stderr.readline()
            seen += line
        assert "up:" in seen, seen
        p.send_signal(sig)
        # 30 s: the stop guard (quad_common.ros_node) kills a stalled stop at 10 s with exit code 1 and a
        # message; a clean stop is exit 0 within well under that on an idle host.
        code = wait_exit(p, 30)
    finally:
        if p.poll() is None:
            p.kill()
    out, err = p.communicate()
    err = seen + err
    assert code == 0, err
    assert "stalled" not in err and "did not stop" not in err and "Traceback" not in err, err


GENERIC = """
import json, sys, threading, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String
from quad_common.hot_path_node import HotPath
rclpy.init()
n = Node("hot_path_generic")
got, out = [], {}
def handler(batch):
    got.extend(m.data for m, _ in batch)
    if "boom" in got:
        raise ValueError("boom")
lock = threading.Lock()
hot = HotPath(n, lock, "generic")
sub = hot.subscribe(String, "hot_in", 10, handler)
hot.start()
pub = n.create_publisher(String, "hot_in", 10)
ex = SingleThreadedExecutor(); ex.add_node(n)
end = time.monotonic() + 60
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
for k in range(5):
    pub.publish(String(data=str(k)))
while len(got) < 5 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
out["in_order"] = got[:5]
out["executor_sees_it"] = ex.can_execute(sub)
try:
    hot.subscribe(String, "late", 10, handler)
    out["late"] = "accepted"
except RuntimeError as e:
    out["late"] = str(e)
pub.publish(String(data="boom"))
while hot.running and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
out["stopped_by_error"] = not hot.running
try:
    hot.stop()
    out["stop"] = "no error"
except RuntimeError as e:
    out["stop"] = str(e)
# A second path, stopped while it waits (no message): it ends, and destroy_node does not hang.
hot2 = HotPath(n, lock, "idle"); hot2.subscribe(String, "idle_in", 10, handler); hot2.start()
time.sleep(0.3)
hot2.stop(); out["idle_stopped"] = not hot2.running
# A third, left running when the context shuts down: it ends by itself.
hot3 = HotPath(n, lock, "at_shutdown"); hot3.subscribe(String, "idle_in3", 10, handler); hot3.start()
time.sleep(0.3)
ex.remove_node(n)
rclpy.shutdown()
t3 = hot3._thread; t3.join(10); out["ended_at_shutdown"] = not t3.is_alive()
print(json.dumps(out))
"""


def test_the_hot_path_loop_in_order_stops_on_request_on_shutdown_and_on_a_handler_error():
    out = subprocess.run([sys.executable, "-c", GENERIC], env=ros_env(new_domain_id()), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["in_order"] == ["0", "1", "2", "3", "4"], r
    assert r["executor_sees_it"] is False
    assert "after start" in r["late"], r
    # The handler's exception ends the thread, says so on stderr, and stop() raises it.
    assert r["stopped_by_error"] and "boom" in r["stop"], r
    assert "hot-path thread failed" in out.stderr
    assert r["idle_stopped"] and r["ended_at_shutdown"], r
