"""Loop health of a real-time node: how late its periodic callback ran, and why.

A node's periodic callback (the controller's watchdog, the simulator's real-time step, the bridge's
tick) should run every period. When it runs late, the process was either busy (a long callback, a
garbage collection: its thread used CPU across the gap) or not running at all (descheduled behind
other processes, or blocked in a system call such as a write to a file that waits for the disk: its
thread used no CPU across the gap). ``StallMeter`` splits each gap three ways from the thread's
scheduler statistics (Linux ``/proc/thread-self/schedstat``: time on the CPU, time runnable but
waiting for one): busy, waiting for a CPU (other processes had the cores), blocked (neither: a
system call, a lock, a page fault). It also times Python's garbage collections (``gc.callbacks``),
so that a stall in a flight's log names its cause. No ROS here; the nodes put ``as_diagnostics()``
on /diagnostics. Without schedstat (not Linux) the CPU time comes from ``time.thread_time`` and the
waiting time is unknown (0).
"""
from __future__ import annotations

import gc
import os
import threading
import time

STALL_S = 0.05      # a gap this much longer than the period counts as a stall (4 mocap samples at 75 Hz)


class StallMeter:
    """Feed ``tick()`` from the periodic callback (period ``period_s``, wall time)."""

    def __init__(self, period_s: float, stall_s: float = STALL_S, watch_gc: bool = True):
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        if not stall_s > 0:
            raise ValueError(f"stall_s must be > 0, got {stall_s!r}")
        self.period_s, self.stall_s = float(period_s), float(stall_s)
        self._wall: float | None = None
        self._cpu = self._wait = 0.0
        self._fd: int | None = None    # the ticking thread's schedstat, opened at its first tick
        self._fd_tried = False
        self.max_gap_s = 0.0           # the longest interval between two ticks
        self.max_gap_cpu_s = 0.0       # the thread's CPU time across that interval
        self.max_gap_wait_s = 0.0      # ... and its time runnable but without a CPU
        self.stalls = 0                # intervals longer than period_s + stall_s, of which the thread was
        self.stalls_busy = 0           # ... running for most of the gap
        self.stalls_waiting = 0        # ... waiting for a CPU for most of the gap
        self.stalls_blocked = 0        # ... neither (blocked in a system call, a lock, a page fault)
        self.gc_max_s = 0.0            # the longest garbage collection
        self.gc_collections = 0
        self._gc_t0: float | None = None
        self._watch_gc = watch_gc
        if watch_gc:
            gc.callbacks.append(self._on_gc)

    def close(self) -> None:
        if self._watch_gc and self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def _sched(self) -> tuple[float, float]:
        """(CPU s, runnable-but-waiting s) of the calling thread since it started."""
        if not self._fd_tried:
            self._fd_tried = True
            try:
                self._fd = os.open(f"/proc/self/task/{threading.get_native_id()}/schedstat", os.O_RDONLY)
            except OSError:
                self._fd = None
        if self._fd is not None:
            try:
                run_ns, wait_ns = os.pread(self._fd, 64, 0).split()[:2]
                return int(run_ns) * 1e-9, int(wait_ns) * 1e-9
            except (OSError, ValueError):
                pass
        return time.thread_time(), 0.0

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        elif self._gc_t0 is not None:
            self.gc_max_s = max(self.gc_max_s, time.perf_counter() - self._gc_t0)
            self.gc_collections += 1
            self._gc_t0 = None

    def tick(self, wall_s: float | None = None, cpu_s: float | None = None, wait_s: float | None = None) -> None:
        """Called at each run of the periodic callback; the clocks are read here unless given (tests)."""
        wall = time.monotonic() if wall_s is None else wall_s
        if cpu_s is None:
            cpu, wait = self._sched()
        else:
            cpu, wait = cpu_s, 0.0 if wait_s is None else wait_s
        if self._wall is not None:
            gap, used, waited = wall - self._wall, cpu - self._cpu, wait - self._wait
            if gap > self.max_gap_s:
                self.max_gap_s, self.max_gap_cpu_s, self.max_gap_wait_s = gap, used, waited
            if gap > self.period_s + self.stall_s:
                self.stalls += 1
                if used > 0.5 * gap:
                    self.stalls_busy += 1
                elif waited > 0.5 * gap:
                    self.stalls_waiting += 1
                else:
                    self.stalls_blocked += 1
        self._wall, self._cpu, self._wait = wall, cpu, wait

    def as_diagnostics(self) -> dict[str, str]:
        return {"loop_max_gap_s": f"{self.max_gap_s:.4f}", "loop_max_gap_cpu_s": f"{self.max_gap_cpu_s:.4f}",
                "loop_max_gap_waiting_s": f"{self.max_gap_wait_s:.4f}",
                "loop_stalls": str(self.stalls), "loop_stalls_busy": str(self.stalls_busy),
                "loop_stalls_waiting": str(self.stalls_waiting), "loop_stalls_blocked": str(self.stalls_blocked),
                "gc_max_s": f"{self.gc_max_s:.4f}", "gc_collections": str(self.gc_collections)}
