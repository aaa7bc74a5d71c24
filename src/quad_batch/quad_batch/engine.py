"""The batched engine's Python side: flight specs -> packed arrays -> the compiled kernel -> results.

``pack(specs)`` gives a ``Batch`` of plain arrays (picklable, what a campaign sends to a worker as one
task); ``fly_batch(batch)`` flies it in this process; ``fly(specs)`` does both. Vehicles do not
interact, so any split of a batch into chunks gives the same per-vehicle results as the whole.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernel as K
from .spec import FlightSpec, initial_state, mt_state, pack_controller, pack_reference, pack_world

CRASH_REASONS = {K.CRASH_NONE: "", K.CRASH_GROUND: "ground contact", K.CRASH_ERROR: "position error",
                 K.CRASH_NON_FINITE: "non-finite command"}


@dataclass
class Batch:
    """The kernel's inputs for N vehicles (rows), and each vehicle's motion-capture seed."""

    law: np.ndarray      # (N,) int64
    W: np.ndarray        # (N, W_SIZE)
    C: np.ndarray        # (N, C_SIZE)
    R: np.ndarray        # (N, R_SIZE)
    x0: np.ndarray       # (N, 13) initial plant state: pos, vel ENU, q ENU<-FLU, ω FLU
    seed: np.ndarray     # (N,) int64: random.Random(seed) drives each vehicle's mocap noise

    def __len__(self) -> int:
        return len(self.law)

    def take(self, idx) -> "Batch":
        return Batch(self.law[idx], self.W[idx], self.C[idx], self.R[idx], self.x0[idx], self.seed[idx])

    @property
    def plant_steps(self) -> int:
        """Plant steps the batch takes if no vehicle crashes."""
        return int(np.sum(np.floor(self.W[:, K.W_T_END] / self.W[:, K.W_DT] + 1e-9)))


def pack(specs: list[FlightSpec]) -> Batch:
    laws, C = zip(*(pack_controller(s.controller) for s in specs)) if specs else ((), ())
    return Batch(np.array(laws, dtype=np.int64).reshape(-1),
                 np.array([pack_world(s) for s in specs]).reshape(-1, K.W_SIZE),
                 np.array(C).reshape(-1, K.C_SIZE),
                 np.array([pack_reference(s.scenario) for s in specs]).reshape(-1, K.R_SIZE),
                 np.array([initial_state(s.scenario) for s in specs]).reshape(-1, 13),
                 np.array([s.world.mocap.seed for s in specs], dtype=np.int64))


def trace_rows(batch: Batch) -> int:
    """Controller steps a flight of the batch can have: one per motion-capture sample."""
    if not len(batch):
        return 0
    return int(np.max(np.ceil(batch.W[:, K.W_T_END] / batch.W[:, K.W_MOCAP_PERIOD]))) + 4


def fly_batch(batch: Batch, traced=()) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """(metrics (N, M_SIZE), {vehicle index: trace rows (n, X_SIZE)}) for the vehicles in ``traced``."""
    n = len(batch)
    mt = np.array([mt_state(s) for s in batch.seed], dtype=np.int64).reshape(n, K.MT_N + 1)
    slots = np.full(n, -1, dtype=np.int64)
    traced = list(traced)
    for k, i in enumerate(traced):
        slots[i] = k
    trace = np.zeros((max(1, len(traced)), trace_rows(batch) if traced else 0, K.X_SIZE))
    metrics = np.zeros((n, K.M_SIZE))
    K.fly_batch(batch.law, np.ascontiguousarray(batch.W), np.ascontiguousarray(batch.C),
                np.ascontiguousarray(batch.R), mt, np.ascontiguousarray(batch.x0), slots, trace, metrics)
    return metrics, {i: trace[k, :int(metrics[i, K.M_ROWS])] for k, i in enumerate(traced)}


def result(metrics_row: np.ndarray) -> dict:
    """One vehicle's figures: RMS and max of the position error over the scored window [m] (None when
    nothing was scored), crashed, why and when [s from the scenario start]."""
    m = metrics_row

    def num(x):
        return None if math.isnan(x) else float(x)
    crashed = bool(m[K.M_CRASHED])
    return {"rms_m": num(m[K.M_RMS]), "max_m": num(m[K.M_MAX]), "crashed": crashed,
            "crash_reason": CRASH_REASONS[int(m[K.M_REASON])], "crash_time_s": num(m[K.M_CRASH_T]) if crashed else None,
            "controller_steps": int(m[K.M_ROWS]), "plant_steps": int(m[K.M_STEPS]),
            "mocap_dropped": int(m[K.M_DROPPED])}


def fly(specs: list[FlightSpec], traced=()) -> tuple[list[dict], dict[int, np.ndarray]]:
    metrics, traces = fly_batch(pack(specs), traced)
    return [result(r) for r in metrics], traces


def warm_up() -> None:
    """Compile the kernel (or load it from numba's cache) before workers are started, so that they
    find it in the cache instead of compiling it each."""
    law = np.zeros(1, dtype=np.int64)
    W = np.zeros((1, K.W_SIZE))
    W[0, K.W_DT] = 1e-3
    W[0, K.W_MASS] = W[0, K.W_G] = W[0, K.W_MOCAP_PERIOD] = 1.0
    W[0, K.W_QUEUE] = 4
    K.fly_batch(law, W, np.zeros((1, K.C_SIZE)), np.zeros((1, K.R_SIZE)),
                np.zeros((1, K.MT_N + 1), dtype=np.int64), np.zeros((1, 13)), np.full(1, -1, dtype=np.int64),
                np.zeros((1, 0, K.X_SIZE)), np.zeros((1, K.M_SIZE)))
