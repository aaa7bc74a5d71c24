"""Starting and stopping the suite's nodes as separate processes, the way a launch file would:
``<exe> --ros-args --params-file A --params-file B -p k:=v -r from:=to``. No ROS imports.

Each node runs in its own session (process group) with its output in ``DIR/logs/<name>.log``;
``stop_all`` sends SIGINT (rclpy's clean shutdown), then SIGTERM, then SIGKILL, so that no
process is left behind, whatever happened.

A node's ``sched`` sets its CPU scheduling (docs/design.md, "CPU priority"):

- ``realtime`` (the chain that closes a real-time loop: controller, bridge, link, the HIL sim):
  nice -10 at start; then, once the nodes are up (``ProcessGroup.promote_realtime``: a starting
  interpreter at SCHED_FIFO would hold both cores of a small host for its imports), SCHED_FIFO at
  ``REALTIME_FIFO_PRIORITY`` on every thread of the process (threads it starts later inherit it), so
  that no ordinary process on the host delays its wake-ups or preempts the DDS thread that holds a lock
  the loop waits for. Where the host refuses (no root, CAP_SYS_NICE or RLIMIT_RTPRIO) it stays at nice
  -10, or 0 where even that is refused. What was applied is kept in ``ProcessGroup.applied``.
  The DDS threads of the flight's other processes (recorder, mission client, operator console) are
  made SCHED_FIFO too (``promote_realtime``). ``QUAD_REALTIME_SCHED=nice`` in the environment keeps
  everything at its niceness (a host where a real-time class is not wanted).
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


def set_realtime(pid: int, priority: int = REALTIME_FIFO_PRIORITY, thread_prefix: str = "") -> bool:
    """SCHED_FIFO on every thread the process has now whose name starts with ``thread_prefix`` (Linux
    schedules threads: sched_setscheduler takes a thread id); threads started later inherit the policy of
    the thread that starts them. False if refused or unsupported."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        for tid in _threads(pid):
            if not thread_prefix or _comm(pid, tid).startswith(thread_prefix):
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (OSError, ValueError):
        return False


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
        """SCHED_FIFO for the running realtime processes (call once they are up: their threads exist),
        and for the DDS threads of every other process of the group and, named ``this_process``, of the
        calling process (the mission client, the operator's console): Fast DDS's shared-memory transport
        locks a receiver's port across processes, so a real-time node publishing to a recorder or a
        mission client waits whenever that receiver's DDS thread was preempted holding the lock
        (docs/design.md, "CPU priority"); their Python keeps its class. The scheduling each has now."""
        fifo = os.environ.get("QUAD_REALTIME_SCHED", "fifo")
        if fifo not in ("fifo", "nice"):
            raise ValueError(f"QUAD_REALTIME_SCHED must be 'fifo' or 'nice', got {fifo!r}")
        if fifo == "nice" or not self._realtime:
            return {n: self.applied[n] for n in self._realtime}
        for name, p in self.procs.items():
            if p.poll() is not None:
                continue
            if name in self._realtime:
                if set_realtime(p.pid):
                    self.applied[name] = f"SCHED_FIFO {REALTIME_FIFO_PRIORITY}"
                elif not self.applied[name].endswith("refused)"):
                    self.applied[name] += " (SCHED_FIFO refused)"
            elif set_realtime(p.pid, thread_prefix=DDS_THREADS):
                self.applied[name] = self.applied[name].split(";")[0] + f"; its DDS threads SCHED_FIFO {REALTIME_FIFO_PRIORITY}"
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
