#!/usr/bin/env python3
"""Where a pose's time goes inside sosm_controller: a benchmark aid (docs/benchmarks.md, "Where the node
path's time goes"). Runs the controller in this process on its executor, with its handlers and its command
publisher wrapped in wall-clock marks, and the latency probe of `quadfly bench ros` in a child process;
prints the medians of each segment of the path, from the rmw's receive time of the pose to the command's
publication, and the probe's own round trip.

    tools/pose_path_timing.py [--samples N] [--executor lean|rclpy]

The marks are on the system clock (the rmw's received_timestamp is). Segments that need the executor's own
wake-up time (``LeanExecutor.on_woke``) are left out under rclpy's executor.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / "src").iterdir()):
    sys.path.insert(0, str(pkg))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--executor", choices=("lean", "rclpy"), default="lean")
    a = ap.parse_args()
    os.environ["QUAD_ROS_EXECUTOR"] = a.executor
    from quad_bringup import fly
    env, _lease = fly.ros_env(None, "pose_path_timing")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    import rclpy

    from quad_common.executor_node import make_executor
    cfg = ROOT / "config"
    rclpy.init(args=["sosm_controller", "--ros-args", "--params-file", str(cfg / "controller_flight_75hz.yaml"),
                     "--params-file", str(cfg / "controller_sim.yaml")])
    from quad_sosm_control.controller_node import ControllerNode
    node = ControllerNode()
    ex = make_executor()
    woke = [0]
    if hasattr(ex, "on_woke"):
        ex.on_woke = lambda: woke.__setitem__(0, time.time_ns())
    rows, cur = [], {}
    poses, twists = node._poses, node._twists

    def on_poses(batch):
        cur.setdefault("pose_rx", batch[-1][1]["received_timestamp"])
        cur["pose_woke"], cur["pose_t0"] = woke[0], time.time_ns()
        poses(batch)
        cur["pose_t1"] = time.time_ns()

    def on_twists(batch):
        cur["twist_rx"], cur["twist_woke"], cur["twist_t0"] = batch[-1][1]["received_timestamp"], woke[0], time.time_ns()
        twists(batch)
        if "pub0" in cur:
            rows.append(dict(cur))
        cur.clear()
    node.hot._entries = [(s, on_poses if h == poses else on_twists) for s, h in node.hot._entries]
    pub = node.pub_cmd

    class Timed:
        def __getattr__(self, k):
            return getattr(pub, k)

        def publish(self, m):
            cur["pub0"] = time.time_ns()
            pub.publish(m)
            cur["pub1"] = time.time_ns()
    node.pub_cmd = Timed()
    ex.add_node(node)
    probe = subprocess.Popen([sys.executable, "-c", (
        "import json, rclpy\nfrom quad_bringup.bringup_node import LatencyProbe\nrclpy.init(args=[])\n"
        f"p = LatencyProbe('quad', 75.0)\nlat = sorted(p.measure({a.samples}))\n"
        "print(json.dumps({'p50_ms': lat[len(lat) // 2] * 1e3, 'p99_ms': lat[int(0.99 * len(lat))] * 1e3}))\n")],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    n_seen = 0
    while probe.poll() is None:
        ex.spin_once(timeout_sec=0.1)
        if len(rows) // 200 > n_seen:
            n_seen = len(rows) // 200
            print(f"  {len(rows)} samples", file=sys.stderr)
    out = json.loads(probe.stdout.read().strip().splitlines()[-1])
    rows = rows[50:]          # the take-off's first samples

    def med(k1, k0):
        return statistics.median((r[k1] - r[k0]) / 1e3 for r in rows)
    seg = {"pose received -> pose handler": med("pose_t0", "pose_rx"),
           "pose handler": med("pose_t1", "pose_t0"),
           "twist received after the pose": med("twist_rx", "pose_rx"),
           "twist handler -> command publish": med("pub0", "twist_t0"),
           "command publish": med("pub1", "pub0"),
           "pose received -> command published": med("pub1", "pose_rx")}
    if woke[0]:
        seg = {"pose received -> executor awake": med("pose_woke", "pose_rx"),
               "executor awake -> pose handler": med("pose_t0", "pose_woke"), **seg}
    print(f"sosm_controller on the {a.executor} executor, {len(rows)} samples, medians [us]:")
    for k, v in seg.items():
        print(f"  {k:40s} {v:7.0f}")
    same = sum(1 for r in rows if r["twist_woke"] == r["pose_woke"]) / len(rows)
    print(f"  twist taken in the pose's wake-up: {100 * same:.0f} % of samples")
    print(f"probe round trip: p50 {out['p50_ms']:.3f} ms, p99 {out['p99_ms']:.3f} ms")
    ex.remove_node(node)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
