"""6-DoF rigid-body plant: the paper's eqs. 1-3 with quaternion kinematics (eq. 6), in ENU/FLU.

Written independently of the controller package, in the plant's own frames:

* world ENU, z up:       m p̈ = T R(q) e_z - m g e_z + F_ext            (eq. 1 in a z-up frame)
* attitude q_wb (FLU->ENU, Hamilton, scalar first):  q̇ = ½ q ⊗ (0, ω)   (eqs. 2, 6)
* body FLU:              J ω̇ = -ω × J ω + τ + d                         (eq. 3, full tensor J)

The paper's F(t) contains gravity (F = m g e_z when the air is still); here gravity is explicit
and ``force_ext_w`` is the disturbance part only. Inputs are held constant over a step (zero-order
hold); the integrator is the classical fixed-step RK4; the quaternion is renormalised each step.
Thrust is clamped at >= 0 (rotors push, they do not pull).

Ground contact: the plane z = 0. The vehicle starts on it, cannot go below it, and lands on it
(vertical and horizontal velocity and body rate go to zero on touchdown: an inelastic contact with
enough friction to stop sliding). While resting, it stays put until the thrust's vertical component
plus the external force lifts more than its weight; the attitude on the ground is held.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .vehicle import VehicleParams

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class PlantState:
    """Ground truth. Units SI."""

    pos_w: Vec3                          # centre of mass in world ENU [m]
    vel_w: Vec3                          # velocity in world ENU [m/s]
    q_wb: tuple[float, float, float, float]  # attitude body FLU -> world ENU (w, x, y, z)
    omega_b: Vec3                        # body angular velocity in FLU [rad/s]

    @staticmethod
    def at_rest(pos_w: Vec3 = (0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> "PlantState":
        h = 0.5 * yaw_rad
        return PlantState(pos_w, (0.0, 0.0, 0.0), (math.cos(h), 0.0, 0.0, math.sin(h)), (0.0, 0.0, 0.0))


class RigidBodyPlant:
    """Fixed-step simulation of one quadrotor airframe driven by collective thrust and body torque."""

    def __init__(self, vehicle: VehicleParams, dt_s: float, state: PlantState | None = None):
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s = {dt_s!r}: must be a positive finite step [s]")
        self.vehicle = vehicle
        self.dt_s = dt_s
        j = vehicle.inertia
        self._j = tuple(tuple(float(v) for v in row) for row in j)
        self._jinv = tuple(tuple(float(v) for v in row) for row in np.linalg.inv(j))
        self._m = vehicle.mass_kg
        self._g = vehicle.gravity_mps2
        self.t_s = 0.0
        s = state if state is not None else PlantState.at_rest()
        self._x = [*s.pos_w, *s.vel_w, *s.q_wb, *s.omega_b]
        self.on_ground = self._x[2] <= 0.0

    @property
    def state(self) -> PlantState:
        x = self._x
        return PlantState((x[0], x[1], x[2]), (x[3], x[4], x[5]), (x[6], x[7], x[8], x[9]),
                          (x[10], x[11], x[12]))

    def set_state(self, state: PlantState) -> None:
        self._x = [*state.pos_w, *state.vel_w, *state.q_wb, *state.omega_b]
        self.on_ground = self._x[2] <= 0.0

    def _deriv(self, x, thrust, tau, force):
        _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
        m = self._m
        # R(q) e_z: the body z axis in world.
        bzx = 2.0 * (qx * qz + qw * qy)
        bzy = 2.0 * (qy * qz - qw * qx)
        bzz = 1.0 - 2.0 * (qx * qx + qy * qy)
        ax = (thrust * bzx + force[0]) / m
        ay = (thrust * bzy + force[1]) / m
        az = (thrust * bzz + force[2]) / m - self._g
        # q̇ = ½ q ⊗ (0, ω)
        dqw = 0.5 * (-qx * wx - qy * wy - qz * wz)
        dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
        dqy = 0.5 * (qw * wy - qx * wz + qz * wx)
        dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
        # J ω̇ = τ - ω × Jω
        j = self._j
        hx = j[0][0] * wx + j[0][1] * wy + j[0][2] * wz
        hy = j[1][0] * wx + j[1][1] * wy + j[1][2] * wz
        hz = j[2][0] * wx + j[2][1] * wy + j[2][2] * wz
        rx = tau[0] - (wy * hz - wz * hy)
        ry = tau[1] - (wz * hx - wx * hz)
        rz = tau[2] - (wx * hy - wy * hx)
        ji = self._jinv
        return (vx, vy, vz, ax, ay, az, dqw, dqx, dqy, dqz,
                ji[0][0] * rx + ji[0][1] * ry + ji[0][2] * rz,
                ji[1][0] * rx + ji[1][1] * ry + ji[1][2] * rz,
                ji[2][0] * rx + ji[2][1] * ry + ji[2][2] * rz)

    def step(self, thrust_n: float, torque_b: Vec3, force_ext_w: Vec3 = (0.0, 0.0, 0.0),
             torque_ext_b: Vec3 = (0.0, 0.0, 0.0)) -> None:
        """Advance one step with the inputs held: thrust [N] along body +z, torques in FLU [N·m],
        external force in ENU [N] (without gravity), external torque d(t) in FLU [N·m]."""
        thrust = thrust_n if thrust_n > 0.0 else 0.0
        x = self._x
        if self.on_ground:
            qx, qy = x[7], x[8]
            lift = thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) + force_ext_w[2] - self._m * self._g
            if lift <= 0.0:
                self.t_s += self.dt_s
                return
            self.on_ground = False
        tau = (torque_b[0] + torque_ext_b[0], torque_b[1] + torque_ext_b[1], torque_b[2] + torque_ext_b[2])
        h = self.dt_s
        f = self._deriv
        k1 = f(x, thrust, tau, force_ext_w)
        x2 = [a + 0.5 * h * b for a, b in zip(x, k1)]
        k2 = f(x2, thrust, tau, force_ext_w)
        x3 = [a + 0.5 * h * b for a, b in zip(x, k2)]
        k3 = f(x3, thrust, tau, force_ext_w)
        x4 = [a + h * b for a, b in zip(x, k3)]
        k4 = f(x4, thrust, tau, force_ext_w)
        h6 = h / 6.0
        xn = [a + h6 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        n = math.sqrt(xn[6] * xn[6] + xn[7] * xn[7] + xn[8] * xn[8] + xn[9] * xn[9])
        xn[6] /= n
        xn[7] /= n
        xn[8] /= n
        xn[9] /= n
        if xn[2] <= 0.0:  # touchdown: stop on the plane z = 0
            xn[2] = 0.0
            xn[3] = xn[4] = xn[5] = 0.0
            xn[10] = xn[11] = xn[12] = 0.0
            self.on_ground = True
        self._x = xn
        self.t_s += h
