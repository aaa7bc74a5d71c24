"""Mixer: collective thrust and body torque (FLU) -> four motor thrusts, with a saturation policy.

Geometry from YAML (the bridge's own calibration of the vehicle): motor positions (x_i, y_i) in FLU,
yaw signs s_i (+1: drag torque on the body along +z), yaw-moment coefficient k_m::

    (T, τx, τy, τz) = A f,  A = [1 ...; y_i ...; -x_i ...; s_i k_m ...]

Unsaturated, ``mix`` is the exact inverse f = A⁻¹ w. When that asks a motor for more than
``thrust_max_n`` or less than ``thrust_min_n``, the command is changed in this order, each step
only as much as needed, so that no motor limit is ever exceeded:

1. yaw torque is scaled down (to zero if need be) — yaw is given up first;
2. then roll/pitch torque is scaled down together (the direction of the tilt torque is kept);
3. then collective thrust is clipped to what four motors within limits can give.

Each step is a scaling f = base + s·d of one part of the command, and the largest feasible s is
found in closed form from the per-motor bounds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quad_common.config import Validated, param

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class MixerParams(Validated):
    frame: str = param("'x' or 'plus' (documentation; the positions define the geometry)", choices=("x", "plus"))
    positions_flu_m: tuple[float, ...] = param("motor positions x1, y1, ..., x4, y4 in body FLU", "m", lo=-1000.0, hi=1000.0)
    yaw_signs: tuple[float, ...] = param("per motor: +1 if its drag torque on the body is +z FLU", lo=-1.0, hi=1.0)
    yaw_moment_coeff_m: float = param("k_m: drag torque per unit thrust", "N·m/N", lo=0.0, lo_open=True, hi=10.0)
    thrust_min_n: float = param("smallest thrust a spinning motor is asked for (armed)", "N", lo=0.0, hi=1000.0)
    thrust_max_n: float = param("largest thrust of one motor", "N", lo=0.0, lo_open=True, hi=1000.0)

    def _validate(self) -> None:
        if len(self.yaw_signs) != 4 or any(s not in (-1.0, 1.0) for s in self.yaw_signs):
            self._fail("yaw_signs", "must be four values, each +1 or -1")
        if len(self.positions_flu_m) != 8:
            self._fail("positions_flu_m", "must have 8 values (x, y per motor)")
        if self.thrust_min_n >= self.thrust_max_n:
            self._fail("thrust_min_n", f"must be below thrust_max_n = {self.thrust_max_n}")
        if abs(np.linalg.det(self.allocation())) < 1e-12:
            self._fail("positions_flu_m", "with these yaw signs the allocation matrix is singular")

    def allocation(self) -> np.ndarray:
        xy = np.array(self.positions_flu_m, dtype=float).reshape(4, 2)
        return np.vstack([np.ones(4), xy[:, 1], -xy[:, 0], self.yaw_moment_coeff_m * np.array(self.yaw_signs)])


@dataclass(frozen=True, slots=True)
class MixResult:
    thrust_n: tuple[float, float, float, float]   # per motor [N]
    yaw_scale: float                              # 1 = yaw as asked
    roll_pitch_scale: float                       # 1 = roll/pitch as asked
    thrust_clipped: bool
    saturated: bool


class Mixer:
    def __init__(self, params: MixerParams):
        self.params = params
        self.a = params.allocation()
        self.a_inv = np.linalg.inv(self.a)
        # Columns of A⁻¹: the motor thrusts per unit of T, τx, τy, τz.
        self._cols = [tuple(float(v) for v in self.a_inv[:, j]) for j in range(4)]

    def _max_scale(self, base, d) -> float:
        """Largest s in [0, 1] with fmin <= base + s d <= fmax for every motor (base feasible)."""
        lo, hi = self.params.thrust_min_n, self.params.thrust_max_n
        s = 1.0
        for b, di in zip(base, d):
            if di > 1e-15:
                s = min(s, (hi - b) / di)
            elif di < -1e-15:
                s = min(s, (lo - b) / di)
        return max(0.0, s)

    def mix(self, thrust_n: float, torque_flu: Vec3) -> MixResult:
        p = self.params
        lo, hi = p.thrust_min_n, p.thrust_max_n
        c_t, c_x, c_y, c_z = self._cols
        t = min(max(thrust_n, 4 * lo), 4 * hi)            # 3. what four motors can give at all
        clipped = t != thrust_n
        f_t = [t * c for c in c_t]                         # equal shares: feasible by construction
        d_rp = [torque_flu[0] * a + torque_flu[1] * b for a, b in zip(c_x, c_y)]
        s_rp = self._max_scale(f_t, d_rp)                  # 2. roll/pitch as much as fits
        base = [a + s_rp * b for a, b in zip(f_t, d_rp)]
        d_y = [torque_flu[2] * c for c in c_z]
        s_y = self._max_scale(base, d_y)                   # 1. yaw, with what is left
        f = tuple(min(hi, max(lo, a + s_y * b)) for a, b in zip(base, d_y))
        return MixResult(f, s_y, s_rp, clipped, clipped or s_rp < 1.0 or s_y < 1.0)

    def wrench(self, thrust_n) -> tuple[float, Vec3]:
        w = self.a @ np.asarray(thrust_n, dtype=float)
        return float(w[0]), (float(w[1]), float(w[2]), float(w[3]))
