#!/usr/bin/env python3
"""The floor under `quadfly bench ros`: two DDS hops between two Python processes doing nothing else
(docs/benchmarks.md, "Where the node path's time goes"). A ping process publishes a PoseStamped at 75 Hz
(BEST_EFFORT, as vrpn_mocap) and times the WrenchStamped an echo process sends back (RELIABLE, as the
command) with the pose's stamp; the ping takes the echo on a thread waiting on a wait set of its own.

    tools/dds_floor.py [--mode fixed|lean|rclpy] [--samples N]

  fixed  the echo waits on one rcl wait set built once, and answers from the wait loop (no executor)
  lean   the echo is an ordinary node on quad_common's LeanExecutor
  rclpy  the echo is an ordinary node on rclpy's SingleThreadedExecutor
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / "src").iterdir()):
    sys.path.insert(0, str(pkg))


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return (QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=5),
            QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10))


def _wait_loop(node, subs, handle, stop=lambda: False):
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _r

    from quad_common.executor_node import take_queued
    ws = _r.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
    while rclpy.ok() and not stop():
        ws.clear_entities()
        for s in subs:
            ws.add_subscription(s.handle)
        ws.wait(200_000_000)
        for s in subs:
            for m, _ in take_queued(s, s.raw):
                handle(m)


def echo(mode: str) -> None:
    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.node import Node
    best, reliable = _qos()
    rclpy.init()
    n = Node("dds_floor_echo")
    pub = n.create_publisher(WrenchStamped, "dds_floor/cmd", reliable)

    def answer(m):
        w = WrenchStamped()
        w.header = m.header
        pub.publish(w)
    ex = None
    try:
        if mode == "fixed":
            sub = n.create_subscription(PoseStamped, "dds_floor/pose", lambda m: None, best)
            _wait_loop(n, [sub], answer)
        else:
            from rclpy.executors import SingleThreadedExecutor

            from quad_common.executor_node import LeanExecutor
            n.create_subscription(PoseStamped, "dds_floor/pose", answer, best)
            ex = LeanExecutor() if mode == "lean" else SingleThreadedExecutor()
            ex.add_node(n)
            ex.spin()
    except Exception:           # the ping's SIGTERM: the context shut down under the wait
        pass
    finally:                    # as quad_common.ros_node.run_node ends a node
        if ex is not None:
            ex.remove_node(n)
            ex.shutdown()
        n.destroy_node()
        rclpy.try_shutdown()


def ping(samples: int, rate_hz: float = 75.0) -> list[float]:
    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.node import Node
    best, reliable = _qos()
    rclpy.init()
    n = Node("dds_floor_ping")
    pub = n.create_publisher(PoseStamped, "dds_floor/pose", best)
    sub = n.create_subscription(WrenchStamped, "dds_floor/cmd", lambda m: None, reliable)
    sent, lat, lock, done = {}, [], threading.Lock(), threading.Event()

    def on_cmd(m):
        t = time.perf_counter()
        with lock:
            t0 = sent.pop((m.header.stamp.sec, m.header.stamp.nanosec), None)
        if t0 is not None:
            lat.append(t - t0)
    waiter = threading.Thread(target=_wait_loop, args=(n, [sub], on_cmd, done.is_set), daemon=True)
    waiter.start()
    end = time.monotonic() + 60
    while (pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0) and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(1.0)
    k, t_next = 0, time.perf_counter()
    while len(lat) < samples and time.monotonic() < end + 120:
        k += 1
        p = PoseStamped()
        p.header.stamp.sec, p.header.stamp.nanosec = 1, k
        with lock:
            sent[(1, k)] = time.perf_counter()
        pub.publish(p)
        t_next += 1.0 / rate_hz
        time.sleep(max(0.0, t_next - time.perf_counter()))
    done.set()
    waiter.join(5.0)            # out of its wait before rclpy goes (a thread left in rcl's wait aborts the exit)
    n.destroy_node()
    rclpy.try_shutdown()
    return sorted(lat)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("fixed", "lean", "rclpy"), default="fixed")
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.echo:
        echo(a.mode)
        return 0
    from quad_bringup import fly
    env, _lease = fly.ros_env(None, "dds_floor")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    child = subprocess.Popen([sys.executable, __file__, "--echo", "--mode", a.mode],
                             env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        lat = ping(a.samples)
    finally:
        child.terminate()
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
    if not lat:
        print("no echo came back", file=sys.stderr)
        return 1
    q = lambda f: lat[min(len(lat) - 1, int(f * len(lat)))] * 1e3     # noqa: E731
    print(f"two DDS hops, echo {a.mode}, {len(lat)} samples: p50 {q(0.5):.3f} ms, p99 {q(0.99):.3f} ms, "
          f"max {lat[-1] * 1e3:.3f} ms (load {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
