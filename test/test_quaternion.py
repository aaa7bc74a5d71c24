"""Quaternion algebra and frame conversions against scipy's Rotation (an independent oracle).

scipy stores quaternions scalar-last (x, y, z, w); ours are scalar-first (w, x, y, z).
"""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quad_sosm_control import frames
from quad_sosm_control import quaternion as qt

RNG = np.random.default_rng(20261212)
SAMPLES = [tuple(Rotation.random(random_state=RNG).as_quat(scalar_first=True)) for _ in range(200)]
VECS = [tuple(v) for v in RNG.normal(size=(200, 3))]


def rot(q):
    return Rotation.from_quat(q, scalar_first=True)


def same_rotation(q, p, tol=1e-12):
    """q and -q are the same rotation."""
    q, p = np.asarray(q), np.asarray(p)
    return min(np.max(np.abs(q - p)), np.max(np.abs(q + p))) < tol


@pytest.mark.parametrize("i", range(0, 200, 7))
def test_product_matches_scipy_composition(i):
    p, q = SAMPLES[i], SAMPLES[(i + 1) % 200]
    expect = (rot(p) * rot(q)).as_quat(scalar_first=True)
    assert same_rotation(qt.mul(p, q), expect)


def test_rotate_and_matrix_match_scipy():
    for q, v in zip(SAMPLES, VECS):
        np.testing.assert_allclose(qt.rotate(q, v), rot(q).apply(v), atol=1e-12)
        np.testing.assert_allclose(np.array(qt.to_rotmat(q)), rot(q).as_matrix(), atol=1e-12)


def test_from_rotmat_inverts_to_rotmat_and_picks_w_nonnegative():
    for q in SAMPLES:
        back = qt.from_rotmat(rot(q).as_matrix())
        assert back[0] >= 0.0
        assert same_rotation(back, q, 1e-10)


def test_conj_is_inverse_and_q_minus_q_are_one_rotation():
    for q in SAMPLES[:50]:
        assert same_rotation(qt.mul(q, qt.conj(q)), qt.IDENTITY)
        neg = tuple(-c for c in q)
        np.testing.assert_allclose(rot(neg).as_matrix(), rot(q).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(qt.to_rotmat(neg), qt.to_rotmat(q), atol=1e-12)


def test_axis_angle_and_exp_match_scipy_rotvec():
    for v in VECS[:50]:
        angle = float(np.linalg.norm(v))
        expect = Rotation.from_rotvec(v).as_quat(scalar_first=True)
        assert same_rotation(qt.from_axis_angle(v, angle), expect)
        # exp_body: q ⊗ exp(ω dt) is a body-frame rotation composed on the right.
        q = SAMPLES[0]
        got = qt.exp_body(q, v, 0.01)
        assert same_rotation(got, (rot(q) * Rotation.from_rotvec(np.asarray(v) * 0.01)).as_quat(scalar_first=True))


def test_angle_and_tilt():
    q = qt.from_axis_angle((1.0, 0.0, 0.0), math.radians(30.0))
    assert math.degrees(qt.angle(q)) == pytest.approx(30.0)
    assert math.degrees(qt.tilt_rad(q)) == pytest.approx(30.0)
    yaw = qt.from_axis_angle((0.0, 0.0, 1.0), 2.0)
    assert qt.tilt_rad(yaw) == pytest.approx(0.0, abs=1e-7)


# Frames: ENU -> I is a 180° turn about x (so is FLU -> A); see frames.py for why not ENU -> NED.
R_I_ENU = Rotation.from_rotvec([math.pi, 0.0, 0.0])
R_FLU_A = Rotation.from_rotvec([math.pi, 0.0, 0.0])


def test_world_and_body_vector_maps_match_the_rotations():
    for v in VECS[:50]:
        np.testing.assert_allclose(frames.vec_i_from_enu(v), R_I_ENU.apply(v), atol=1e-12)
        np.testing.assert_allclose(frames.vec_a_from_flu(v), R_FLU_A.inv().apply(v), atol=1e-12)
        np.testing.assert_allclose(frames.vec_enu_from_i(frames.vec_i_from_enu(v)), v, atol=1e-15)
        np.testing.assert_allclose(frames.vec_flu_from_a(frames.vec_a_from_flu(v)), v, atol=1e-15)


def test_attitude_map_is_the_composition_of_rotations():
    for q in SAMPLES[:50]:
        expect = (R_I_ENU * rot(q) * R_FLU_A).as_quat(scalar_first=True)
        got = frames.q_ia_from_q_enu_flu(q)
        assert same_rotation(got, expect)
        assert same_rotation(frames.q_enu_flu_from_q_ia(got), q)


def test_a_body_vector_maps_the_same_either_way_round():
    """R_IA · v_A must equal (ENU->I)(R_ENU,FLU · v_FLU): the conversions agree with each other."""
    for q, v in zip(SAMPLES[:50], VECS[:50]):
        via_paper = qt.rotate(frames.q_ia_from_q_enu_flu(q), frames.vec_a_from_flu(v))
        via_ros = frames.vec_i_from_enu(qt.rotate(q, v))
        np.testing.assert_allclose(via_paper, via_ros, atol=1e-12)


def test_yaw_zero_in_ros_is_yaw_zero_for_the_paper():
    assert same_rotation(frames.q_ia_from_q_enu_flu(qt.IDENTITY), qt.IDENTITY)
