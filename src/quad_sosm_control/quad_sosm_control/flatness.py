"""Differential flatness of the quadrotor (world ENU, body FLU, z up): from a reference point
(position and its derivatives up to jerk, yaw and yaw rate) and a commanded acceleration, the
desired attitude q_d and body rate Ω_d that the attitude loop is to track, and the thrust direction.

    a_c  = commanded acceleration, gravity included  (= desired specific force, m/s²)
    z_d  = a_c / |a_c|                                    thrust direction
    q_d  = the rotation taking e_z to z_d with heading ψ (``attitude_from_acceleration``)
    Ω_d  = R_dᵀ Ṙ_d  with ȧ_c = j (the reference jerk) and ψ̇: the derivative of the construction
           along (j, ψ̇), taken by a central difference of the map itself (``body_rate_feedforward``)

The closed form of the roll/pitch part is Ω_d,xy = (−h·y_d, h·x_d), h = (j − (z_d·j) z_d)/|a_c|
(Mellinger & Kumar 2011), which the tests check; the yaw rate of this construction is not Mellinger's
ψ̇ e_z·z_d (that belongs to another one and is off by up to 2 rad/s on a 1 Hz circle of 0.5 m, which the
finite-difference test found), hence the derivative of the map.

    Ω̇_d  = dΩ_d/dt with ä_c = s (the reference snap), ψ̈ = 0: a second difference of the same map
           (``body_acceleration_feedforward``)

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
    snap_enu: Vec3 = ZERO          # [m/s⁴] (Ω̇_d feed-forward)


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a: Vec3) -> tuple[Vec3, float]:
    n = math.sqrt(_dot(a, a))
    return (a[0] / n, a[1] / n, a[2] / n), n


def limit_specific_force(acc_cmd_enu: Vec3, gravity_mps2: float, tilt_max_rad: float,
                         acc_max_mps2: float = math.inf) -> Vec3:
    """A commanded specific force (gravity included, ENU) made flyable: the vertical part at least
    0.1 g (never ask for downward force) and at most ``acc_max``; the horizontal part shortened (its
    direction kept) to the tilt limit and to what ``acc_max`` leaves once the vertical part is served
    (altitude first: a saturated vehicle that keeps its tilt loses height, then everything)."""
    x, y, z = acc_cmd_enu
    z = max(z, 0.1 * gravity_mps2)
    hmax = z * math.tan(tilt_max_rad)
    z = min(z, acc_max_mps2)
    hmax = min(hmax, math.sqrt(max(0.0, acc_max_mps2 * acc_max_mps2 - z * z)))
    h = math.hypot(x, y)
    if h > hmax:
        x *= hmax / h
        y *= hmax / h
    return (x, y, z)


def attitude_from_acceleration(acc_cmd_enu: Vec3, yaw_rad: float) -> tuple[Quat, tuple[Vec3, Vec3, Vec3]]:
    """q_d (ENU <- FLU) whose body z is along ``acc_cmd_enu`` (not zero), and its axes (x, y, z) in ENU.

    Lee et al. 2010, Mellinger & Kumar 2011: y_d = z_d × x_c / |z_d × x_c|, x_c = (cos ψ, sin ψ, 0);
    the body x axis keeps the heading ψ in the horizontal plane. Undefined at z_d ∥ x_c (90° pitch
    toward the heading): there body y is taken along (−sin ψ, cos ψ, 0). (The split "shortest tilt,
    then yaw" was tried as well: on the 1 Hz circle it asks for −3.5 rad/s of body yaw where this
    one asks for −0.23, and the yaw axis is the weakest; it flew worse.)
    """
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


def attitude_tilt_yaw(acc_cmd_enu: Vec3, yaw_rad: float) -> tuple[Quat, tuple[Vec3, Vec3, Vec3]]:
    """q_d = q_tilt ⊗ q_z(ψ): the shortest rotation taking e_z to the direction of ``acc_cmd_enu``, after
    a yaw ψ about e_z; and its axes (x, y, z) in ENU. Singular only upside down. On a circle flown at
    tilt θ and rate ω it turns the body about its z axis at the constant −ω(1 − cos θ): no yaw
    torque in steady state, where the heading construction's body yaw rate swings (1 Hz circle of
    0.5 m: ±11 rad/s, 111 rad/s² — 0.45 N·m of yaw torque on the paper's vehicle, ~10× what its
    motors give at that thrust)."""
    z, _ = _unit(acc_cmd_enu)
    w = math.sqrt(max(0.0, 2.0 * (1.0 + z[2])))
    qtilt = (0.5 * w, -z[1] / w, z[0] / w, 0.0) if w > 1e-9 else (0.0, 1.0, 0.0, 0.0)
    q = qt.mul(qtilt, (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)))
    r = qt.to_rotmat(q)
    return q, ((r[0][0], r[1][0], r[2][0]), (r[0][1], r[1][1], r[2][1]), (r[0][2], r[1][2], r[2][2]))


CONSTRUCTIONS = {"heading": attitude_from_acceleration, "tilt_yaw": attitude_tilt_yaw}


def body_rate_feedforward(acc_cmd_enu: Vec3, jerk_enu: Vec3, yaw_rad: float, yaw_rate_rps: float,
                          eps_s: float = 2e-5, construction: str = "heading") -> Vec3:
    """Ω_d (body FLU) of ``attitude_from_acceleration`` while the commanded force changes at the
    reference's jerk and the heading at ψ̇: the derivative of the map along (j, ψ̇), by a central
    difference over ±``eps_s`` (truncation O(ε²): ~1e-7 rad/s on a 1 Hz circle; rounding ~1e-11).
    ``construction``: a key of ``CONSTRUCTIONS``."""
    att = CONSTRUCTIONS[construction]
    (a0, a1, a2), (j0, j1, j2) = acc_cmd_enu, jerk_enu      # unrolled (issue 14), the same operations
    qa, _ = att((a0 - eps_s * j0, a1 - eps_s * j1, a2 - eps_s * j2), yaw_rad - eps_s * yaw_rate_rps)
    qb, _ = att((a0 + eps_s * j0, a1 + eps_s * j1, a2 + eps_s * j2), yaw_rad + eps_s * yaw_rate_rps)
    dq = qt.mul(qt.conj(qa), qb)
    if dq[0] < 0.0:
        dq = (-dq[0], -dq[1], -dq[2], -dq[3])
    n = math.sqrt(dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3])
    if n < 1e-15:
        return ZERO
    k = 2.0 * math.atan2(n, dq[0]) / n / (2.0 * eps_s)
    return (dq[1] * k, dq[2] * k, dq[3] * k)


def desired(point: FlatPoint, acc_cmd_enu: Vec3, construction: str = "heading") -> tuple[Quat, Vec3, Vec3, float]:
    """(q_d ENU<-FLU, Ω_d FLU, z_d ENU, |a_c|) for a commanded specific force ``acc_cmd_enu``."""
    q, axes = CONSTRUCTIONS[construction](acc_cmd_enu, point.yaw_rad)
    n = math.sqrt(_dot(acc_cmd_enu, acc_cmd_enu))
    return q, body_rate_feedforward(acc_cmd_enu, point.jerk_enu, point.yaw_rad, point.yaw_rate_rps,
                                    construction=construction), axes[2], n


def _rotvec(dq: Quat) -> Vec3:
    """log of a unit quaternion as a rotation vector (the short way) [rad]."""
    if dq[0] < 0.0:
        dq = (-dq[0], -dq[1], -dq[2], -dq[3])
    n = math.sqrt(dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3])
    if n < 1e-300:
        return ZERO
    k = 2.0 * math.atan2(n, dq[0]) / n
    return (dq[1] * k, dq[2] * k, dq[3] * k)


def body_acceleration_feedforward(acc_cmd_enu: Vec3, jerk_enu: Vec3, snap_enu: Vec3, yaw_rad: float,
                                  yaw_rate_rps: float, h_s: float = 1e-3, construction: str = "heading") -> Vec3:
    """Ω̇_d (body FLU) of the attitude ``construction`` along a_c(t) = a_c + j t + s t²/2, ψ(t) = ψ + ψ̇ t.

    With q(t) = q(0) ⊗ exp(φ(t)), φ(0) = 0, the body rate is Ω = J_r(φ) φ̇ and, at t = 0, Ω̇ = φ̈ (the
    derivative of J_r = I − ½[φ×] + … contributes ½ φ̇ × φ̇ = 0). log(q(0)* q(h)) = φ(h) and
    log(q(−h)* q(0)) = −φ(−h), so their difference is φ(h) + φ(−h) = h² φ̈ + O(h⁴): a central second
    difference in the body frame of q(0). Truncation ~h²/12 of ω² relative (3e-6 on a 1 Hz circle),
    rounding ~1e-16/h² rad/s²."""
    att = CONSTRUCTIONS[construction]
    (a0, a1, a2), (j0, j1, j2), (s0, s1, s2) = acc_cmd_enu, jerk_enu, snap_enu

    def q_at(t: float) -> Quat:           # a0 + j t + ½ s t², unrolled (issue 14), the same operations
        return att((a0 + j0 * t + 0.5 * s0 * t * t, a1 + j1 * t + 0.5 * s1 * t * t, a2 + j2 * t + 0.5 * s2 * t * t),
                   yaw_rad + yaw_rate_rps * t)[0]
    qm, q0, qp = q_at(-h_s), q_at(0.0), q_at(h_s)
    fwd = _rotvec(qt.mul(qt.conj(q0), qp))
    bwd = _rotvec(qt.mul(qt.conj(qm), q0))
    k = 1.0 / (h_s * h_s)
    return ((fwd[0] - bwd[0]) * k, (fwd[1] - bwd[1]) * k, (fwd[2] - bwd[2]) * k)
