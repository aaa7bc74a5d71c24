"""The one place where ROS frames meet the paper's frames. Used only at boundaries.

* ROS (REP 103): world **ENU** (z up), body **FLU** (x forward, y left, z up).
* Paper (eqs. 1-3, 38, 44): world frame **I** with z down (gravity +g e_z) and body frame **A**,
  FRD (x forward, y right, z down; thrust along -e_z^b). The paper writes R : A -> I, so the
  attitude here is ``q_ia`` and vectors are ``pos_i``, ``vel_i``, ``omega_a``, ``torque_a``.

Frame I is ENU turned 180° about its x axis (x_I = x_ENU, y_I = -y_ENU, z_I = -z_ENU), the same
flip that turns FLU into FRD. Consequence: a vehicle at yaw 0 in ROS is at yaw 0 in the paper's
equations, which eq. 38 needs (it assumes yaw ≈ 0). The geographic ENU->NED swap of
px4_ros_com would put ROS yaw 0 at paper yaw 90° and turn the position torque of eq. 38 by 90°,
making the x-y loop unstable; a motion-capture world has no north anyway. See docs/design.md.

Both maps are 180° rotations, hence their own inverses; names still say the direction.
"""
from __future__ import annotations

from . import quaternion as qt
from .quaternion import Quat, Vec3

# 180° about x: the rotation between ENU and I, and between FLU and A.
Q_FLIP_X: Quat = (0.0, 1.0, 0.0, 0.0)


def vec_i_from_enu(v_enu: Vec3) -> Vec3:
    """World vectors (position, velocity, force): ROS ENU -> paper I."""
    return (v_enu[0], -v_enu[1], -v_enu[2])


def vec_enu_from_i(v_i: Vec3) -> Vec3:
    return (v_i[0], -v_i[1], -v_i[2])


def vec_a_from_flu(v_flu: Vec3) -> Vec3:
    """Body vectors (angular velocity, torque): ROS FLU -> paper A (FRD)."""
    return (v_flu[0], -v_flu[1], -v_flu[2])


def vec_flu_from_a(v_a: Vec3) -> Vec3:
    return (v_a[0], -v_a[1], -v_a[2])


def q_ia_from_q_enu_flu(q_enu_flu: Quat) -> Quat:
    """Attitude ROS -> paper: q_IA = q_I,ENU ⊗ q_ENU,FLU ⊗ q_FLU,A, with both flips 180° about x.

    For q = (w, x, y, z) this is (w, x, -y, -z): conjugation by a 180° turn about x.
    """
    return qt.mul(qt.mul(Q_FLIP_X, q_enu_flu), qt.conj(Q_FLIP_X))


def q_enu_flu_from_q_ia(q_ia: Quat) -> Quat:
    return qt.mul(qt.mul(qt.conj(Q_FLIP_X), q_ia), Q_FLIP_X)
