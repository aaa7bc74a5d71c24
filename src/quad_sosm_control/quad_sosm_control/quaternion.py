"""Unit-quaternion algebra, one convention for the whole controller package.

Convention (stated once, used everywhere here): **Hamilton** product, **scalar first**
``q = (w, x, y, z)``. ``q_ab`` rotates vectors from frame ``b`` into frame ``a``:
``v_a = q_ab ⊗ (0, v_b) ⊗ q_ab*``, and ``q_ac = q_ab ⊗ q_bc``. Kinematics with the body angular
velocity ``omega_b`` is ``q̇_ab = ½ q_ab ⊗ (0, omega_b)`` (paper eq. 6).

Plain tuples of floats: 3- and 4-vectors are too small for numpy to pay off in a 1 kHz loop.
"""
from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def mul(p: Quat, q: Quat) -> Quat:
    """Hamilton product p ⊗ q."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw)


def conj(q: Quat) -> Quat:
    """Conjugate = inverse of a unit quaternion: q_ba from q_ab."""
    return (q[0], -q[1], -q[2], -q[3])


def norm(q: Quat) -> float:
    return math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


def normalize(q: Quat) -> Quat:
    n = norm(q)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotate(q_ab: Quat, v_b: Vec3) -> Vec3:
    """v_a = R(q_ab) v_b, without forming the matrix."""
    w, x, y, z = q_ab
    vx, vy, vz = v_b
    # t = 2 q_vec × v ; v' = v + w t + q_vec × t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


def to_rotmat(q_ab: Quat) -> tuple[Vec3, Vec3, Vec3]:
    """Rotation matrix R_ab (rows), v_a = R_ab v_b."""
    w, x, y, z = q_ab
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def from_rotmat(r) -> Quat:
    """Unit quaternion q_ab (w >= 0) from a rotation matrix R_ab (Shepperd's method)."""
    m00, m01, m02 = r[0]
    m10, m11, m12 = r[1]
    m20, m21, m22 = r[2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    q = normalize(q)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def from_axis_angle(axis: Vec3, angle_rad: float) -> Quat:
    """Eq. 4: q = (cos(μ/2), e sin(μ/2)) for the unit Euler axis e and angle μ."""
    ax, ay, az = axis
    n = math.sqrt(ax * ax + ay * ay + az * az)
    s = math.sin(0.5 * angle_rad) / n
    return (math.cos(0.5 * angle_rad), ax * s, ay * s, az * s)


def exp_body(q_ab: Quat, omega_b: Vec3, dt_s: float) -> Quat:
    """q_ab advanced by a constant body rate over dt (exact solution of eq. 6 for constant ω)."""
    wx, wy, wz = omega_b
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    if rate * dt_s < 1e-12:
        return q_ab
    return normalize(mul(q_ab, from_axis_angle(omega_b, rate * dt_s)))


def angle(q: Quat) -> float:
    """Rotation angle in [0, π] of q (q and -q are the same rotation)."""
    v = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return 2.0 * math.atan2(v, abs(q[0]))


def tilt_rad(q_ab: Quat) -> float:
    """Angle between body z and world z axes (valid for ENU/FLU and NED/FRD alike)."""
    w, x, y, z = q_ab
    r22 = 1.0 - 2.0 * (x * x + y * y)
    return math.acos(max(-1.0, min(1.0, r22)))
