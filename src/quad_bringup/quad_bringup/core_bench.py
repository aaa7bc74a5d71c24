"""`quadfly bench core`: the controller core's cost per motion-capture pose, without ROS (issue 14).

The inputs are recorded once from a closed-loop offline flight (``flight_offline``: the simulator core
and ``FlightCore`` wired directly, 75 Hz pose + twist like vrpn_mocap): arm, take off to 1 m, then the
built-in circle (0.5 m, 10 s). Then they are replayed into a fresh ``FlightCore`` built from the same
parameters, and only the replay is timed: everything the node's pose callback hands to the core
(``on_pose`` and ``on_twist``: input checks, pairing, supervisor, safety, the SOSM step or tracking
mode with the predictor) and the watchdog ticks in between. The core is deterministic, so the replay
reproduces the recorded commands exactly; the bench checks that (``commands_identical``).

Two figures per controller file, both including the watchdog ticks between poses (~1.3 a pose at
100 Hz): µs per pose, this process's CPU time over a whole replay divided by its poses, median of
repeats (the wait for a core on a loaded host is not counted; its caches still are); and with
``--callgrind`` instructions per pose: ``valgrind --tool=callgrind`` on a process that loads the
recording, builds the core and replays the flight, and on one that does the same without feeding
it, the difference divided by the poses (imports, start-up and the core's construction cancel; the
count does not depend on the host's load).
"""
from __future__ import annotations

import dataclasses
import os
import pickle
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# the files `bench ros` (paper mode) and the tracking bench fly; the sim overrides (no bridge) after each
CORE_FILES = ("controller_flight_75hz.yaml", "controller_tracking_75hz.yaml", "controller_tracking_75hz_radio.yaml")
RADIO_FILE = "controller_tracking_75hz_radio.yaml"      # flown behind a 25 ms radio (the realistic world's)
FLIGHT_S = 16.0          # arm at 0.5 s, ~3 s of take-off, the 10 s circle, some hover
ARM_S = 0.5


def _params(name: str):
    from . import config
    d = config.config_dir()
    cp = config.load_controller([d / name, d / "controller_sim.yaml"])
    # after the take-off the core starts its built-in trajectory: the circle of the shipped files' section
    return dataclasses.replace(cp, trajectory=dataclasses.replace(cp.trajectory, type="circle"))


class _Recorder:
    """Stands in for the FlightCore of an OfflineFlight, recording every input call in order."""

    def __init__(self, core, events: list):
        self._core, self._events = core, events

    def __getattr__(self, name):
        return getattr(self._core, name)

    def on_pose(self, pose, rx_s, now_s, superseded=False):
        cmd = self._core.on_pose(pose, rx_s, now_s, superseded)
        self._events.append(("pose", (pose, rx_s, now_s, superseded), _key(cmd)))
        return cmd

    def on_twist(self, twist, rx_s, now_s, superseded=False):
        cmd = self._core.on_twist(twist, rx_s, now_s, superseded)
        self._events.append(("twist", (twist, rx_s, now_s, superseded), _key(cmd)))
        return cmd

    def tick(self, rx_s, now_s=None):
        cmd = self._core.tick(rx_s, now_s)
        self._events.append(("tick", (rx_s, now_s), _key(cmd)))
        return cmd


def _key(cmd):
    """What must be identical between two runs on the same inputs: the command and the law's internals."""
    if cmd is None:
        return None
    return (cmd.stamp_s, cmd.thrust_n, cmd.torque_flu, cmd.source, cmd.state.value, cmd.failsafe.value,
            cmd.ref_pos_enu, cmd.saturated, None if cmd.output is None else dataclasses.astuple(cmd.output))


def record(name: str) -> list:
    """The input calls of one closed-loop offline flight with the controller file ``name``."""
    from . import config
    from .flight_offline import OfflineFlight
    from .radio import Link
    d = config.config_dir()
    sim = config.load_sim_node([d / "paper_vehicle.yaml", d / "sim_flight.yaml"])
    link = Link(0.025, 0.005, 0.0) if name == RADIO_FILE else None
    f = OfflineFlight(sim, _params(name), link=link)
    events: list = []
    core = f.core
    f.core = _Recorder(core, events)
    f.run_until(ARM_S)
    for what in ("arm", "takeoff"):
        now = f.sim.t_s
        ok, why = getattr(core, what)(now)
        if not ok:
            raise RuntimeError(f"core bench, {name}: {what} refused: {why}")
        events.append((what, (now,), None))
    f.run_until(FLIGHT_S)
    if core.state.value != "FLYING":
        raise RuntimeError(f"core bench, {name}: the recorded flight ended in {core.state.value}, not FLYING")
    return events


def replay(name: str, events: list, params=None, check: bool = False):
    """A fresh core fed ``events``: (this process's CPU seconds for the whole replay, poses, commands
    identical to the recorded ones, or None unless ``check``). No timer per call: a CPU-time clock costs
    ~10 µs a read on this VM (a system call), a wall clock ~1 µs; both would be most of what is measured."""
    from quad_sosm_control.flight_core import FlightCore
    core = FlightCore(params if params is not None else _params(name))
    poses = sum(1 for e in events if e[0] == "pose")
    on_pose, on_twist, tick = core.on_pose, core.on_twist, core.tick
    if check:
        same = True
        for kind, args, want in events:
            if kind == "pose":
                cmd = on_pose(*args)
            elif kind == "twist":
                cmd = on_twist(*args)
            elif kind == "tick":
                cmd = tick(*args)
            else:
                getattr(core, kind)(*args)
                continue
            same = same and _key(cmd) == want
        return 0.0, poses, same
    t0 = time.process_time()
    for kind, args, _ in events:
        if kind == "pose":
            on_pose(*args)
        elif kind == "twist":
            on_twist(*args)
        elif kind == "tick":
            tick(*args)
        else:
            getattr(core, kind)(*args)
    return time.process_time() - t0, poses, None


def _callgrind_ir(pickle_path: Path, name: str, replays: int) -> int:
    """Instructions executed by a process that loads the recording, builds a core and feeds it the
    recording (``replays`` 1) or nothing (0)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cg.out"
        code = ("import pickle, sys; from quad_bringup import core_bench as b; ev = pickle.load(open(sys.argv[1], 'rb')); "
                "p = b._params(sys.argv[2]); b.replay(sys.argv[2], ev if sys.argv[3] == '1' else [], p)")
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, "-c", code,
                            str(pickle_path), name, str(replays)], capture_output=True, text=True)
        m = re.search(r"Collected : (\d+)", r.stderr)
        if r.returncode != 0 or m is None:
            raise RuntimeError(f"callgrind failed ({r.returncode}): {r.stderr[-2000:]}")
        return int(m.group(1))


def bench_core(files=CORE_FILES, repeats: int = 7, callgrind: bool = False, progress: bool = True) -> dict:
    """µs per pose (median of ``repeats`` replays) and, with ``callgrind``, instructions per pose."""
    res: dict = {"python": platform.python_version(), "machine": platform.machine(),
                 "load_average_1min": os.getloadavg()[0], "flight_s": FLIGHT_S, "files": {}}
    for name in files:
        events = record(name)
        params = _params(name)
        _, poses, same = replay(name, events, params, check=True)
        us = [replay(name, events, params)[0] / poses * 1e6 for _ in range(repeats)]
        r = {"poses": poses, "us_per_pose_median": statistics.median(us), "us_per_pose_min": min(us),
             "commands_identical": same}
        if callgrind:
            if shutil.which("valgrind") is None:
                raise RuntimeError("--callgrind: valgrind is not installed")
            with tempfile.TemporaryDirectory() as tmp:
                pk = Path(tmp) / "events.pkl"
                pk.write_bytes(pickle.dumps(events))
                none, one = _callgrind_ir(pk, name, 0), _callgrind_ir(pk, name, 1)
            r["instructions_per_pose"] = (one - none) / poses
        res["files"][name] = r
        if progress:
            print(f"[bench core] {name}: {r['us_per_pose_median']:.1f} us per pose"
                  + (f", {r['instructions_per_pose']:.0f} instructions per pose" if callgrind else ""),
                  file=sys.stderr, flush=True)
    return res


def print_core(res: dict) -> None:
    print(f"quadfly bench core  (Python {res['python']}, {res['machine']}, load {res['load_average_1min']:.2f}): "
          f"FlightCore.on_pose + on_twist + watchdog ticks, CPU per 75 Hz pose, {res['flight_s']:.0f} s flight replayed")
    for name, r in res["files"].items():
        ir = f"{r['instructions_per_pose']:10.0f} instr/pose" if "instructions_per_pose" in r else ""
        print(f"  {name:<38} {r['poses']:5d} poses  {r['us_per_pose_median']:7.1f} us/pose (min {r['us_per_pose_min']:.1f})"
              f"  {ir}  replay identical: {r['commands_identical']}")
