"""Differential flatness of the quadrotor (world ENU, body FLU, z up): from a reference point
(position and its derivatives up to jerk, yaw and yaw rate) and a commanded acceleration, the
desired attitude q_d and body rate Ω_d that the attitude loop is to track, and the thrust direction.

Construction (Mellinger & Kumar 2011, Lee et al. 2010; z up):

    a_c  = commanded acceleration, gravity included  (= desired specific force, m/s²)
    z_d  = a_c / |a_c|                                    thrust direction
    x_c  = (cos ψ, sin ψ, 0),  y_d = z_d × x_c / |z_d × x_c|,  x_d = y_d × z_d
    h_Ω  = (j − (z_d·j) z_d) / |a_c|                      j = jerk of the reference
    Ω_d  = (−h_Ω·y_d,  h_Ω·x_d,  ψ̇ e_z·z_d)               body FLU

Ω_d is a feed-forward from the reference's jerk only (no derivative of the feedback terms: a
measured-noise derivative would enter the rate loop). Tested against finite differences of q_d(t).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import quaternion as qt
from .quaternion import Quat, Vec3

ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class FlatPoint:
    """A reference point of a flat output trajectory, world ENU."""

    pos_enu: Vec3                  # [m]
    vel_enu: Vec3 = ZERO           # [m/s]
    acc_enu: Vec3 = ZERO           # [m/s²]
    jerk_enu: Vec3 = ZERO          # [m/s³]
    yaw_rad: float = 0.0           # ψ, heading of the body x axis about ENU z
    yaw_rate_rps: float = 0.0      # ψ̇ [rad/s]


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a: Vec3) -> tuple[Vec3, float]:
    n = math.sqrt(_dot(a, a))
    return (a[0] / n, a[1] / n, a[2] / n), n


def attitude_from_acceleration(acc_cmd_enu: Vec3, yaw_rad: float) -> tuple[Quat, tuple[Vec3, Vec3, Vec3]]:
    """q_d (ENU <- FLU) whose body z is along ``acc_cmd_enu`` (must not be zero) with heading ψ, and
    its axes (x_d, y_d, z_d) in ENU. Near z_d ∥ x_c (90° pitch) the heading falls back to body y
    along (−sin ψ, cos ψ, 0)."""
    z, _ = _unit(acc_cmd_enu)
    xc = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    y = _cross(z, xc)
    ny = math.sqrt(_dot(y, y))
    if ny < 1e-6:
        x = _cross((-math.sin(yaw_rad), math.cos(yaw_rad), 0.0), z)
        x, _ = _unit(x)
        y = _cross(z, x)
    else:
        y = (y[0] / ny, y[1] / ny, y[2] / ny)
        x = _cross(y, z)
    # rotation matrix with columns x, y, z (body axes in ENU)
    r = ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]))
    return qt.from_rotmat(r), (x, y, z)


def body_rate_feedforward(axes: tuple[Vec3, Vec3, Vec3], acc_norm: float, jerk_enu: Vec3,
                          yaw_rate_rps: float) -> Vec3:
    """Ω_d (body FLU) of the attitude of ``attitude_from_acceleration`` as the reference moves."""
    x, y, z = axes
    jz = _dot(jerk_enu, z)
    h = tuple((jerk_enu[i] - jz * z[i]) / acc_norm for i in range(3))
    return (-_dot(h, y), _dot(h, x), yaw_rate_rps * z[2])


def desired(point: FlatPoint, acc_cmd_enu: Vec3) -> tuple[Quat, Vec3, Vec3, float]:
    """(q_d ENU<-FLU, Ω_d FLU, z_d ENU, |a_c|) for a commanded specific force ``acc_cmd_enu``."""
    q, axes = attitude_from_acceleration(acc_cmd_enu, point.yaw_rad)
    n = math.sqrt(_dot(acc_cmd_enu, acc_cmd_enu))
    return q, body_rate_feedforward(axes, n, point.jerk_enu, point.yaw_rate_rps), axes[2], n
