"""Campaigns: a batch split into chunks, each chunk one task, flown on an engine.

* ``InProcess``: this process (one core).
* ``LocalPool``: a process pool on this machine (the default; no service to start).
* ``DaskCluster``: a Dask distributed scheduler at an address (``dask scheduler`` and ``dask worker``
  processes on this or other machines, the same software installed); the optional extra
  ``quad_batch[dask]``.

Vehicles do not interact and each carries its own seed, so the per-vehicle results do not depend on
the engine, the number of workers or the chunking (test_batch_campaign).
"""
from __future__ import annotations

import math
import multiprocessing
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from .engine import Batch, fly_batch, warm_up


def fly_chunk(batch: Batch) -> tuple[np.ndarray, float]:
    """A task: the per-vehicle metrics of one chunk (quad_batch.kernel M_* columns) and the CPU time
    the worker spent on it [s] (what the wall time would be on an idle core)."""
    t0 = time.process_time()
    m = fly_batch(batch)[0]
    return m, time.process_time() - t0


def chunks(batch: Batch, size: int) -> list[Batch]:
    return [batch.take(slice(i, i + size)) for i in range(0, len(batch), size)]


class InProcess:
    name = "in-process"
    workers = 1

    def map(self, tasks: list[Batch]) -> Iterator[tuple[int, np.ndarray]]:
        for i, t in enumerate(tasks):
            yield i, fly_chunk(t)

    def close(self) -> None:
        pass


class LocalPool:
    """``workers`` processes, spawned: a fresh interpreter each, which loads the kernel from numba's
    on-disk cache that ``warm_up`` filled here first (~1 s a worker). Not forked: numpy's BLAS threads
    make every process multi-threaded, and a forked child of a threaded process can deadlock."""

    name = "process-pool"

    def __init__(self, workers: int):
        self.workers = workers
        warm_up()
        self._pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=warm_up)

    def map(self, tasks):
        futures = {self._pool.submit(fly_chunk, t): i for i, t in enumerate(tasks)}
        for f in as_completed(futures):
            yield futures[f], f.result()

    def close(self) -> None:
        self._pool.shutdown(cancel_futures=True)


class DaskCluster:
    """A running Dask distributed scheduler (``tcp://host:port``); its workers must have quad_sosm
    installed (the kernel compiles, or loads from their numba cache, on each worker's first task)."""

    name = "dask"

    def __init__(self, address: str, timeout_s: float = 30.0):
        try:
            from distributed import Client
        except ImportError as e:
            raise RuntimeError("--scheduler needs the Dask extra: pip install 'quad_batch[dask]' "
                               "(tools/setup.sh installs requirements-dask.lock)") from e
        self.address = address
        self.client = Client(address, timeout=timeout_s)
        self.workers = len(self.client.scheduler_info().get("workers", {}))
        if self.workers == 0:
            self.client.wait_for_workers(1, timeout=timeout_s)
            self.workers = len(self.client.scheduler_info()["workers"])

    def map(self, tasks):
        from distributed import as_completed as dask_completed
        futures = [self.client.submit(fly_chunk, t, pure=False) for t in tasks]
        index = {f.key: i for i, f in enumerate(futures)}
        for f in dask_completed(futures):
            yield index[f.key], f.result()

    def close(self) -> None:
        self.client.close()


def make_engine(workers: int | None = None, scheduler: str | None = None):
    if scheduler:
        return DaskCluster(scheduler)
    workers = workers or multiprocessing.cpu_count()
    return InProcess() if workers == 1 else LocalPool(workers)


class Progress:
    """Flights done, rate and ETA on stderr: one line rewritten on a terminal, else a line every ~2 s."""

    def __init__(self, total: int, label: str, enabled: bool = True, stream=None):
        stream = stream or sys.stderr
        self.total, self.label, self.enabled, self.stream = total, label, enabled, stream
        self.t0 = time.monotonic()
        self.done = 0
        self._last = -math.inf
        self._tty = enabled and stream.isatty()

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.monotonic()
        if not self._tty and now - self._last < 2.0 and self.done < self.total:
            return
        self._last = now
        el = now - self.t0
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        msg = (f"[{self.label}] {self.done}/{self.total} flights ({100 * self.done / self.total:3.0f} %)  "
               f"{rate:7.0f} flights/s  elapsed {el:5.1f} s  ETA {eta:5.1f} s")
        print(("\r" + msg) if self._tty else msg, end="" if self._tty else "\n", file=self.stream, flush=True)
        if self._tty and self.done >= self.total:
            print(file=self.stream)


def run(batch: Batch, engine, chunk_size: int,
        on_done: Callable[[int], None] | None = None) -> tuple[np.ndarray, float]:
    """(the metrics of every vehicle of ``batch`` in batch order, the workers' CPU seconds), flown chunk
    by chunk on ``engine``."""
    tasks = chunks(batch, chunk_size)
    out: list[np.ndarray | None] = [None] * len(tasks)
    cpu = 0.0
    for i, (m, c) in engine.map(tasks):
        out[i] = m
        cpu += c
        if on_done is not None:
            on_done(len(m))
    return (np.vstack(out) if out else np.zeros((0, 0))), cpu
