"""Rotors and ESCs of the simulated vehicle, in its own geometry (body FLU).

Each motor i sits at (x_i, y_i) in FLU and pushes f_i [N] along +z_b. Its drag torque on the body
is s_i·k_m·f_i about +z_b (s_i = +1 when the rotor turns clockwise seen from above). So

    T   = Σ f_i
    τ_x = Σ y_i f_i,   τ_y = -Σ x_i f_i,   τ_z = Σ s_i k_m f_i       (the allocation matrix A)

The motor thrust follows its command with a first-order lag (time constant τ_m, exact
discretisation over a step) and is limited to [thrust_min, thrust_max]: a saturated command is not
what the plant gets.

``wrench_to_motor_commands`` is what an onboard mixer does when the simulator is driven by a body
wrench directly (no bridge): the inverse allocation, then a plain per-motor clip. The bridge has
its own mixer with a priority-aware saturation policy; this one is the vehicle's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quad_common.config import Validated, param

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class MotorParams(Validated):
    """Rotor geometry and dynamics (body FLU)."""

    model: str = param("'ideal': the plant gets the commanded wrench as is (the paper's assumption); "
                       "'motors': allocation, saturation and first-order lag per motor",
                       choices=("ideal", "motors"))
    positions_flu_m: tuple[float, ...] = param("motor positions (x1, y1, x2, y2, ...) in body FLU", "m", lo=-1000.0, hi=1000.0)
    yaw_signs: tuple[float, ...] = param("per motor: +1 if its drag torque on the body is +z (rotor "
                                         "clockwise seen from above), -1 otherwise", lo=-1.0, hi=1.0)
    yaw_moment_coeff_m: float = param("k_m: drag torque per unit thrust", "N·m/N", lo=0.0, lo_open=True, hi=10.0)
    thrust_max_n: float = param("largest thrust of one motor", "N", lo=0.0, lo_open=True, hi=1000.0)
    thrust_min_n: float = param("smallest thrust of one motor while spinning", "N", lo=0.0, hi=1000.0)
    time_constant_s: float = param("first-order lag of a motor's thrust", "s", lo=0.0, hi=3600.0)

    def _validate(self) -> None:
        n = len(self.yaw_signs)
        if n != 4:
            self._fail("yaw_signs", f"must have 4 entries (a quadrotor), has {n}")
        if len(self.positions_flu_m) != 2 * n:
            self._fail("positions_flu_m", f"must have {2 * n} values (x, y per motor)")
        if any(s not in (-1.0, 1.0) for s in self.yaw_signs):
            self._fail("yaw_signs", "each must be +1 or -1")
        if self.thrust_min_n >= self.thrust_max_n:
            self._fail("thrust_min_n", f"must be below thrust_max_n = {self.thrust_max_n}")
        if abs(np.linalg.det(self.allocation())) < 1e-12:
            self._fail("positions_flu_m", "with these yaw signs the allocation matrix is singular")

    def allocation(self) -> np.ndarray:
        """A (4x4): (T, τx, τy, τz) = A f."""
        xy = np.array(self.positions_flu_m, dtype=float).reshape(-1, 2)
        return np.vstack([np.ones(len(xy)), xy[:, 1], -xy[:, 0],
                          self.yaw_moment_coeff_m * np.array(self.yaw_signs, dtype=float)])


def x_frame_positions(arm_m: float) -> tuple[float, ...]:
    """Positions of a × quad, PX4 order: front-right, back-left, front-left, back-right."""
    a = arm_m / math.sqrt(2.0)
    return (a, -a, -a, a, a, a, -a, -a)


class MotorSet:
    """Four motors: commands -> lagged, limited thrusts -> body wrench."""

    def __init__(self, params: MotorParams):
        self.params = params
        self._a = params.allocation()
        self._a_inv = np.linalg.inv(self._a)
        self._rows = [tuple(float(v) for v in row) for row in self._a]
        self._inv_rows = [tuple(float(v) for v in row) for row in self._a_inv]
        self.thrust_n = [0.0, 0.0, 0.0, 0.0]     # actual per-motor thrust [N]
        self.command_n = [0.0, 0.0, 0.0, 0.0]    # last per-motor command [N] (after the clip)
        self._decay_dt = None
        self._decay = 0.0

    def wrench_to_motor_commands(self, thrust_n: float, torque_flu: Vec3) -> list[float]:
        """Inverse allocation, then clip each motor to its limits (thrust 0 = motors stopped)."""
        p = self.params
        w = (thrust_n, torque_flu[0], torque_flu[1], torque_flu[2])
        out = []
        for row in self._inv_rows:
            f = row[0] * w[0] + row[1] * w[1] + row[2] * w[2] + row[3] * w[3]
            out.append(min(p.thrust_max_n, max(p.thrust_min_n, f)))
        return out

    def set_commands(self, commands_n: list[float]) -> None:
        p = self.params
        self.command_n = [min(p.thrust_max_n, max(0.0, c)) for c in commands_n]

    def stop(self) -> None:
        self.command_n = [0.0, 0.0, 0.0, 0.0]

    def step(self, dt_s: float) -> None:
        """Advance the lag over dt: f += (f_cmd - f)(1 - exp(-dt/τ_m))."""
        tau = self.params.time_constant_s
        if tau == 0.0:
            self.thrust_n = list(self.command_n)
            return
        if dt_s != self._decay_dt:
            self._decay_dt = dt_s
            self._decay = 1.0 - math.exp(-dt_s / tau)
        k = self._decay
        self.thrust_n = [f + (c - f) * k for f, c in zip(self.thrust_n, self.command_n)]

    def wrench(self) -> tuple[float, Vec3]:
        """(T [N], τ_FLU [N·m]) produced by the actual motor thrusts."""
        f = self.thrust_n
        r = self._rows
        vals = [row[0] * f[0] + row[1] * f[1] + row[2] * f[2] + row[3] * f[3] for row in r]
        return vals[0], (vals[1], vals[2], vals[3])
