"""The alternative that was measured against the compiled kernel: the 1 kHz part of the batch (motor
lag, allocation, RK4 of the rigid body with the full inertia tensor, ground contact) vectorised over
the vehicles with numpy, one array operation per term for all N at once.

Kept so that ``quadfly bench sim`` can re-measure the choice (docs/design.md, "Batched engine"); the
campaigns run the kernel. Same equations and operation order as quad_sim_node.rigid_body and
motors (test_batch_numpy_plant_is_the_scalar_plant).
"""
from __future__ import annotations

import numpy as np


class NumpyPlants:
    """N airframes with motors, stepped together. Per vehicle: mass [kg], J and J⁻¹ (FLU) [kg·m²],
    allocation A (4x4, FLU), motor lag factor 1 - exp(-dt/τ), gravity [m/s²], step dt [s]."""

    def __init__(self, mass_kg, inertia_flu, alloc, lag_k, gravity_mps2: float, dt_s: float):
        self.m = np.asarray(mass_kg, dtype=float)
        self.j = np.asarray(inertia_flu, dtype=float)          # (N, 3, 3)
        self.jinv = np.linalg.inv(self.j)
        self.a = np.asarray(alloc, dtype=float)                 # (N, 4, 4)
        self.k = np.asarray(lag_k, dtype=float)
        self.g, self.dt = gravity_mps2, dt_s
        n = len(self.m)
        self.x = np.zeros((13, n))                              # one row per state component
        self.x[6] = 1.0
        self.f = np.zeros((4, n))                               # motor thrusts [N]
        self.on_ground = self.x[2] <= 0.0

    def _deriv(self, x, thrust, tau):
        vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x[3:]
        bzx = 2.0 * (qx * qz + qw * qy)
        bzy = 2.0 * (qy * qz - qw * qx)
        bzz = 1.0 - 2.0 * (qx * qx + qy * qy)
        j, ji = self.j, self.jinv
        hx = j[:, 0, 0] * wx + j[:, 0, 1] * wy + j[:, 0, 2] * wz
        hy = j[:, 1, 0] * wx + j[:, 1, 1] * wy + j[:, 1, 2] * wz
        hz = j[:, 2, 0] * wx + j[:, 2, 1] * wy + j[:, 2, 2] * wz
        rx = tau[0] - (wy * hz - wz * hy)
        ry = tau[1] - (wz * hx - wx * hz)
        rz = tau[2] - (wx * hy - wy * hx)
        return np.array([vx, vy, vz, thrust * bzx / self.m, thrust * bzy / self.m, thrust * bzz / self.m - self.g,
                         0.5 * (-qx * wx - qy * wy - qz * wz), 0.5 * (qw * wx + qy * wz - qz * wy),
                         0.5 * (qw * wy - qx * wz + qz * wx), 0.5 * (qw * wz + qx * wy - qy * wx),
                         ji[:, 0, 0] * rx + ji[:, 0, 1] * ry + ji[:, 0, 2] * rz,
                         ji[:, 1, 0] * rx + ji[:, 1, 1] * ry + ji[:, 1, 2] * rz,
                         ji[:, 2, 0] * rx + ji[:, 2, 1] * ry + ji[:, 2, 2] * rz])

    def step(self, motor_commands_n: np.ndarray) -> None:
        """One dt for every vehicle with the per-motor commands (4, N) held."""
        self.f = self.f + (motor_commands_n - self.f) * self.k
        a, f = self.a, self.f
        w = [a[:, r, 0] * f[0] + a[:, r, 1] * f[1] + a[:, r, 2] * f[2] + a[:, r, 3] * f[3] for r in range(4)]
        thrust = np.maximum(w[0], 0.0)
        tau = w[1:]
        x, h = self.x, self.dt
        qx, qy = x[7], x[8]
        resting = self.on_ground & (thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) - self.m * self.g <= 0.0)
        k1 = self._deriv(x, thrust, tau)
        k2 = self._deriv(x + 0.5 * h * k1, thrust, tau)
        k3 = self._deriv(x + 0.5 * h * k2, thrust, tau)
        k4 = self._deriv(x + h * k3, thrust, tau)
        xn = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        xn[6:10] /= np.sqrt(xn[6] * xn[6] + xn[7] * xn[7] + xn[8] * xn[8] + xn[9] * xn[9])
        down = xn[2] <= 0.0
        xn[2:6, down] = 0.0
        xn[10:13, down] = 0.0
        self.x = np.where(resting, x, xn)
        self.on_ground = resting | (~resting & down)
