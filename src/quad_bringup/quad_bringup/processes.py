"""Starting and stopping the suite's nodes as separate processes, the way a launch file would:
``<exe> --ros-args --params-file A --params-file B -p k:=v -r from:=to``. No ROS imports.

Each node runs in its own session (process group) with its output in ``DIR/logs/<name>.log``;
``stop_all`` sends SIGINT (rclpy's clean shutdown), then SIGTERM, then SIGKILL, so that no
process is left behind, whatever happened.

A node's ``nice`` sets its CPU priority: the niceness of the process and, where the kernel groups each
session for scheduling (autogroup), of its session's group, without which a process alone in its session
would compete as if not niced at all. Raising a niceness (> 0: yield) needs no privilege; lowering it
(< 0: priority) needs root or CAP_SYS_NICE and is skipped without.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


def executable(name: str) -> str:
    """A console script of the suite: next to this Python (the venv), else on PATH."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"executable {name!r} not found next to {sys.executable} nor on PATH")
    return found


@dataclass
class NodeSpec:
    name: str                      # for logs
    exe: str                       # console script name (quad_sim, sosm_controller, ...)
    params_files: list[Path] = field(default_factory=list)
    params: dict[str, str] = field(default_factory=dict)     # -p name:=value
    remaps: dict[str, str] = field(default_factory=dict)     # -r from:=to
    nice: int = 0                  # > 0: yield the CPU (no deadline); < 0: priority (deadlines), if allowed

    def argv(self) -> list[str]:
        a = [executable(self.exe), "--ros-args"]
        for f in self.params_files:
            a += ["--params-file", str(f)]
        for k, v in self.params.items():
            a += ["-p", f"{k}:={v}"]
        for k, v in self.remaps.items():
            a += ["-r", f"{k}:={v}"]
        return a


def set_priority(pid: int, nice: int) -> None:
    """Best effort: the niceness of the process (a child just started: its threads inherit it), and of
    its session's autogroup when the kernel has them (/proc/sys/kernel/sched_autogroup_enabled)."""
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
    except OSError:
        pass
    try:
        with open(f"/proc/{pid}/autogroup", "w") as f:
            f.write(str(nice))
    except OSError:
        pass


class ProcessGroup:
    def __init__(self, log_dir: Path, env: dict[str, str]):
        self.log_dir = log_dir
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs = []
        log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        log = open(self.log_dir / f"{spec.name}.log", "w")
        self._logs.append(log)
        p = subprocess.Popen(spec.argv(), stdout=log, stderr=subprocess.STDOUT, env=self.env,
                             start_new_session=True)
        if spec.nice:
            set_priority(p.pid, spec.nice)
        self.procs[spec.name] = p
        return p

    def start_argv(self, name: str, argv: list[str], nice: int = 0) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "w")
        self._logs.append(log)
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
        if nice:
            set_priority(p.pid, nice)
        self.procs[name] = p
        return p

    def dead(self) -> dict[str, int]:
        """Nodes that have exited, with their exit codes."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        p = self.procs[name]
        if p.poll() is None:
            os.killpg(p.pid, sig)

    def stop_all(self, grace_s: float = 5.0, last: tuple[str, ...] = ()) -> None:
        """SIGINT, then SIGTERM, then SIGKILL; the processes named in ``last`` (the recorder) only
        after all the others have gone, so that they see everything until the end."""
        first = {n: p for n, p in self.procs.items() if n not in last}
        self._stop(list(first.values()), grace_s)
        self._stop([p for n, p in self.procs.items() if n in last], grace_s)
        for log in self._logs:
            log.close()

    def _stop(self, procs, grace_s: float) -> None:
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [p for p in procs if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for p in alive:
                try:
                    p.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass

    def log_tail(self, name: str, lines: int = 20) -> str:
        try:
            return "\n".join((self.log_dir / f"{name}.log").read_text().splitlines()[-lines:])
        except OSError:
            return ""
