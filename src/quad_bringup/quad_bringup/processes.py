"""Starting and stopping the suite's nodes as separate processes, the way a launch file would:
``<exe> --ros-args --params-file A --params-file B -p k:=v -r from:=to``. No ROS imports.

Each node runs in its own session (process group) with its output in ``DIR/logs/<name>.log``;
``stop_all`` sends SIGINT (rclpy's clean shutdown), then SIGTERM, then SIGKILL, so that no
process is left behind, whatever happened.

A node's ``sched`` sets its CPU scheduling (docs/design.md, "CPU priority"):

- ``realtime`` (the chain that closes a real-time loop: controller, bridge, link, the HIL sim):
  nice -10 (0 where the host refuses a negative niceness). Once the nodes are up,
  ``ProcessGroup.promote_realtime`` makes the DDS threads of every process of the group (and of the
  calling process) SCHED_FIFO at ``REALTIME_FIFO_PRIORITY``, so that no ordinary process preempts a DDS
  thread holding a shared-memory port lock that the loop waits for. The nodes' Python threads stay in
  the time-sharing class: the whole chain at SCHED_FIFO was tried and dropped (beside a second suite
  18-32 % of the controller's poses were superseded in a burst, against 2.5 % at nice -10, and HIL
  take-offs failed on a 0.11 s mocap gap; equal FIFO priorities do not preempt each other on wake-up).
  What was applied is kept in ``ProcessGroup.applied``.
- ``background`` (the recorder: queues, no deadline): nice +10 (no privilege needed).
- ``normal``: left as it is.

A niceness is set on the process and, where the kernel groups each session for scheduling (autogroup),
on its session's group, without which a process alone in its session would compete as if not niced at
all.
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


SCHED_CLASSES = ("realtime", "normal", "background")
REALTIME_FIFO_PRIORITY = 10     # SCHED_FIFO 1..99; below the kernel's threaded interrupt handlers (50)
REALTIME_FALLBACK_NICE = -10
BACKGROUND_NICE = 10


@dataclass
class NodeSpec:
    name: str                      # for logs
    exe: str                       # console script name (quad_sim, sosm_controller, ...)
    params_files: list[Path] = field(default_factory=list)
    params: dict[str, str] = field(default_factory=dict)     # -p name:=value
    remaps: dict[str, str] = field(default_factory=dict)     # -r from:=to
    sched: str = "normal"          # "realtime" | "normal" | "background" (module docstring)

    def __post_init__(self):
        if self.sched not in SCHED_CLASSES:
            raise ValueError(f"NodeSpec {self.name!r}: sched must be one of {SCHED_CLASSES}, got {self.sched!r}")

    def argv(self) -> list[str]:
        a = [executable(self.exe), "--ros-args"]
        for f in self.params_files:
            a += ["--params-file", str(f)]
        for k, v in self.params.items():
            a += ["-p", f"{k}:={v}"]
        for k, v in self.remaps.items():
            a += ["-r", f"{k}:={v}"]
        return a


def set_priority(pid: int, nice: int) -> bool:
    """Best effort: the niceness of the process (a child just started: its threads inherit it), and of
    its session's autogroup when the kernel has them (/proc/sys/kernel/sched_autogroup_enabled). True
    if the process's niceness was set."""
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
        ok = True
    except OSError:
        ok = False
    try:
        with open(f"/proc/{pid}/autogroup", "w") as f:
            f.write(str(nice))
    except OSError:
        pass
    return ok


def _threads(pid: int) -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return [pid]


def _comm(pid: int, tid: int) -> str:
    try:
        with open(f"/proc/{pid}/task/{tid}/comm") as f:
            return f.read().strip()
    except OSError:
        return ""


def set_realtime(pid: int, priority: int = REALTIME_FIFO_PRIORITY, thread_prefix: str = "") -> int | None:
    """SCHED_FIFO on every thread the process has now whose name starts with ``thread_prefix`` (Linux
    schedules threads: sched_setscheduler takes a thread id); threads started later inherit the policy of
    the thread that starts them. The number of threads set; None if refused or unsupported."""
    if not hasattr(os, "sched_setscheduler"):
        return None
    n = 0
    try:
        for tid in _threads(pid):
            if not thread_prefix or _comm(pid, tid).startswith(thread_prefix):
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
                n += 1
    except ProcessLookupError:      # a thread (or the process) ended meanwhile
        return n
    except (OSError, ValueError):
        return None
    return n


# Fast DDS names its threads dds.<role>[.<port>] (dds.shm.7411, dds.udp.7412, dds.ev.0, dds.asyn.0.0, ...).
DDS_THREADS = "dds."


def apply_sched(pid: int, sched: str) -> str:
    """The scheduling of class ``sched`` for a process just started (a realtime one: its niceness;
    SCHED_FIFO comes with ``ProcessGroup.promote_realtime``); what was applied, in words."""
    if sched == "realtime":
        if set_priority(pid, REALTIME_FALLBACK_NICE):
            return f"nice {REALTIME_FALLBACK_NICE}"
        return "nice 0 (a negative niceness refused)"
    if sched == "background":
        return f"nice {BACKGROUND_NICE}" if set_priority(pid, BACKGROUND_NICE) else "nice 0"
    return "default"


class ProcessGroup:
    def __init__(self, log_dir: Path, env: dict[str, str]):
        self.log_dir = log_dir
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.applied: dict[str, str] = {}       # node -> the scheduling it got (apply_sched)
        self._realtime: list[str] = []
        self._logs = []
        log_dir.mkdir(parents=True, exist_ok=True)

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        log = open(self.log_dir / f"{spec.name}.log", "w")
        self._logs.append(log)
        p = subprocess.Popen(spec.argv(), stdout=log, stderr=subprocess.STDOUT, env=self.env,
                             start_new_session=True)
        self._started(spec.name, p, spec.sched)
        return p

    def _started(self, name: str, p: subprocess.Popen, sched: str) -> None:
        self.applied[name] = apply_sched(p.pid, sched)
        self.procs[name] = p
        if sched == "realtime":
            self._realtime.append(name)

    def promote_realtime(self, this_process: str | None = None) -> dict[str, str]:
        """SCHED_FIFO for the DDS threads of every running process of the group (call once they are up:
        their threads exist) and, named ``this_process``, of the calling process (the mission client, the
        operator's console): Fast DDS's shared-memory transport locks a receiver's port across processes,
        so a real-time node publishing to a recorder or a mission client waited whenever that receiver's
        DDS thread was preempted holding the lock (docs/design.md, "CPU priority"). Python threads keep
        their class (a realtime node's: nice -10). The scheduling each has now."""
        fifo = os.environ.get("QUAD_REALTIME_SCHED", "fifo")
        if fifo not in ("fifo", "nice"):
            raise ValueError(f"QUAD_REALTIME_SCHED must be 'fifo' or 'nice', got {fifo!r}")
        if fifo == "nice" or not self._realtime:
            return {n: self.applied[n] for n in self._realtime}
        for name, p in self.procs.items():
            if p.poll() is not None:
                continue
            n = set_realtime(p.pid, thread_prefix=DDS_THREADS)
            if n:
                self.applied[name] = self.applied[name].split(";")[0] + f"; its DDS threads SCHED_FIFO {REALTIME_FIFO_PRIORITY}"
            elif n is None and not self.applied[name].endswith("refused)"):
                self.applied[name] += " (SCHED_FIFO refused)"
        if this_process is not None and set_realtime(os.getpid(), thread_prefix=DDS_THREADS):
            self.applied[this_process] = f"its DDS threads SCHED_FIFO {REALTIME_FIFO_PRIORITY}"
        return {n: a for n, a in self.applied.items() if n in self._realtime or "SCHED_FIFO" in a}

    def start_argv(self, name: str, argv: list[str], sched: str = "normal") -> subprocess.Popen:
        if sched not in SCHED_CLASSES:
            raise ValueError(f"start_argv {name!r}: sched must be one of {SCHED_CLASSES}, got {sched!r}")
        log = open(self.log_dir / f"{name}.log", "w")
        self._logs.append(log)
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
        self._started(name, p, sched)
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
