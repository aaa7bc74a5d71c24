"""The controller step against values derived by hand from the paper's equations."""
import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quad_common.config import ConfigError, from_params
from quad_sosm_control.gains import SosmGains
from quad_sosm_control.sosm import Measurement, Reference, SosmController

PAPER = dict(kd_diag=(2.0, 2.0, 2.0), gamma_diag=(0.001, 0.001, 0.001), alpha=4.0, k_sd=200.0,
             sigma_max=1e6, k1=8.0, k2=6.0, k1_bar=8.0, k2_bar=6.0, l1=2.0, l2=1.0,
             mass_kg=0.422, gravity_mps2=9.81)
LEVEL = (1.0, 0.0, 0.0, 0.0)


def gains(**over):
    return SosmGains(**{**PAPER, **over})


def ref(pos=(0.0, 0.0, 0.0), q=LEVEL, omega=(0.0, 0.0, 0.0), pc=True, seg=0):
    return Reference(pos, q, omega, pc, seg)


def test_at_rest_on_target_commands_hover_thrust_and_no_torque():
    c = SosmController(gains())
    out = c.step(Measurement((0.1, 0.1, -0.5), (0, 0, 0), LEVEL, (0, 0, 0)), ref((0.1, 0.1, -0.5)), 0.0)
    assert out.torque_a == (0.0, 0.0, 0.0)
    assert out.thrust_n == pytest.approx(0.422 * 9.81, rel=1e-15)


def test_first_step_is_t0_and_second_step_follows_eqs_11_to_20():
    # State: rolled θ = 0.2 rad about body x, rolling at 0.5 rad/s, displaced and moving.
    th, w1 = 0.2, 0.5
    q = (math.cos(th / 2), math.sin(th / 2), 0.0, 0.0)
    pos, vel = (0.3, -0.2, -1.0), (0.05, 0.1, -0.2)
    meas = Measurement(pos, vel, q, (w1, 0.0, 0.0))
    r = ref((0.0, 0.0, -1.5))
    c = SosmController(gains())
    out0 = c.step(meas, r, 0.0)
    # t0: S_d = S(t0) so S_q = 0, σ = 0, S_r = 0, τ_a = 0 (eqs. 13, 15, 17, 20).
    s1 = w1 + 4.0 * math.sin(th / 2)                        # eq. 14 with q_e = (sin θ/2, 0, 0)
    assert out0.s_d == pytest.approx((s1, 0.0, 0.0), abs=1e-15)
    assert out0.s_q == (0.0, 0.0, 0.0) and out0.tau_a == (0.0, 0.0, 0.0)
    # eq. 38: τ_p1 = -k1 ẏ - k2 (y - y_d) = -8(0.1) - 6(-0.2) = 0.4 ; τ_p2 = 8(0.05) + 6(0.3) = 2.2
    assert out0.tau_p == pytest.approx((0.4, 2.2, 0.0), abs=1e-15)
    # eq. 44: T = m [l1 ż + l2 (z - z_d) + g] = 0.422 (2(-0.2) + (-1 + 1.5) + 9.81)
    assert out0.thrust_n == pytest.approx(0.422 * (-0.4 + 0.5 + 9.81), rel=1e-14)

    out1 = c.step(meas, r, 0.001)
    decay = math.exp(-200.0 * 0.001)                        # eq. 15 one sample after t0
    sq1 = s1 * (1.0 - decay)                                # eq. 13
    sigma1 = 0.001 * 1.0                                    # eq. 12, sgn(S_q1) = +1 over 1 ms
    sr1 = sq1 + 0.001 * sigma1                              # eq. 17
    assert out1.s_q[0] == pytest.approx(sq1, rel=1e-12)
    assert out1.sigma == pytest.approx((sigma1, 0.0, 0.0), abs=1e-15)
    assert out1.tau_a == pytest.approx((-2.0 * sr1, 0.0, 0.0), rel=1e-12)   # eq. 20
    assert out1.torque_a == pytest.approx((-2.0 * sr1 + 0.4, 2.2, 0.0), rel=1e-12)
    # Ω_r of eq. 11 and S_r = Ω - Ω_r (10) must agree with eq. 17.
    omega_r1 = 0.0 - 4.0 * math.sin(th / 2) + s1 * decay - 0.001 * sigma1
    assert out1.s_r[0] == pytest.approx(w1 - omega_r1, rel=1e-12)


def test_attitude_error_is_the_body_frame_error_qd_conj_times_q():
    rng = np.random.default_rng(7)
    c = SosmController(gains())
    for _ in range(50):
        q = tuple(Rotation.random(random_state=rng).as_quat(scalar_first=True))
        qd = tuple(Rotation.random(random_state=rng).as_quat(scalar_first=True))
        c.reset()
        out = c.step(Measurement((0, 0, 0), (0, 0, 0), q, (0, 0, 0)), ref(q=qd), 0.0)
        e = (Rotation.from_quat(qd, scalar_first=True).inv() * Rotation.from_quat(q, scalar_first=True))
        expect = e.as_quat(scalar_first=True)   # scipy may return -expect: compare with the sign of q0e
        sign = math.copysign(1.0, out.q0e) * math.copysign(1.0, expect[0])
        assert out.q0e == pytest.approx(sign * expect[0], abs=1e-12)
        np.testing.assert_allclose(out.q_e, sign * expect[1:], atol=1e-12)


def test_position_control_off_gives_no_position_torque_and_weight_thrust():
    c = SosmController(gains())
    out = c.step(Measurement((5, 5, -3), (1, 1, 1), LEVEL, (0, 0, 0)), ref(pc=False), 0.0)
    assert out.tau_p == (0.0, 0.0, 0.0)
    assert out.thrust_n == pytest.approx(0.422 * 9.81)


def test_segment_change_restarts_t0_of_eq_15():
    c = SosmController(gains())
    meas = Measurement((0, 0, 0), (0, 0, 0), LEVEL, (0.0, 0.0, 0.0))
    c.step(meas, ref(), 0.0)
    for _ in range(10):
        c.step(meas, ref(), 0.001)
    # Ω_d jumps to 31.4 rad/s with a new segment: at that step S_q must be exactly 0 (eq. 13).
    out = c.step(meas, ref(omega=(31.4, 0.0, 0.0), seg=1), 0.001)
    assert out.s_q == (0.0, 0.0, 0.0)
    assert out.s_d == pytest.approx((-31.4, 0.0, 0.0))
    # Same jump without a new segment: S_d keeps its old (zero) value, the full step hits S_q.
    c2 = SosmController(gains())
    c2.step(meas, ref(), 0.0)
    out2 = c2.step(meas, ref(omega=(31.4, 0.0, 0.0)), 0.001)
    assert out2.s_q[0] == pytest.approx(-31.4)


def test_sigma_is_bounded_by_sigma_max():
    c = SosmController(gains(sigma_max=0.005))
    meas = Measurement((0, 0, 0), (0, 0, 0), LEVEL, (1.0, -1.0, 0.0))
    c.step(meas, ref(), 0.0)
    for _ in range(100):
        out = c.step(Measurement((0, 0, 0), (0, 0, 0), LEVEL, (2.0, -2.0, 0.0)), ref(), 0.001)
    assert out.sigma == pytest.approx((0.005, -0.005, 0.0))


def test_step_is_deterministic():
    a, b = SosmController(gains()), SosmController(gains())
    meas = Measurement((0.1, 0.2, -0.3), (0.01, 0.0, 0.2), (0.99, 0.1, 0.0, 0.0), (0.1, 0.2, 0.3))
    for k in range(20):
        assert a.step(meas, ref(), 0.001 * (k > 0)) == b.step(meas, ref(), 0.001 * (k > 0))


@pytest.mark.parametrize("field,value,words", [
    ("kd_diag", (2.0, -1.0, 2.0), "must be > 0"),
    ("kd_diag", (2.0, 2.0), "must have 3 elements"),
    ("gamma_diag", (0.0, 0.001, 0.001), "must be > 0"),
    ("alpha", 0.0, "must be > 0"),
    ("k_sd", -5.0, "must be > 0"),
    ("l2", 0.0, "must be > 0"),
    ("l1", float("nan"), "must be finite"),
    ("mass_kg", float("inf"), "must be finite"),
    ("k1", "8", "must be a number"),
])
def test_gains_validation_names_the_field_and_value(field, value, words):
    with pytest.raises(ConfigError) as e:
        gains(**{field: value})
    msg = str(e.value)
    assert f"SosmGains.{field}" in msg and repr(value) in msg and words in msg


def test_gains_are_frozen():
    g = gains()
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.alpha = 5.0


def test_gains_from_params_refuse_unknown_and_missing_keys():
    flat = {f"gains.{k}": (list(v) if isinstance(v, tuple) else v) for k, v in PAPER.items()}
    assert from_params(SosmGains, flat, "gains.") == gains()
    with pytest.raises(ConfigError, match="unknown parameter.*gains.kd_dag"):
        from_params(SosmGains, {**flat, "gains.kd_dag": [1, 1, 1]}, "gains.")
    del flat["gains.alpha"]
    with pytest.raises(ConfigError, match="missing parameter.*gains.alpha"):
        from_params(SosmGains, flat, "gains.")
