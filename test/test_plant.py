"""Rigid-body plant against closed forms and conservation laws."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quad_common.config import ConfigError
from quad_sim_node.rigid_body import PlantState, RigidBodyPlant
from quad_sim_node.vehicle import VehicleParams, inertia_flu_from_frd

# The paper's inertia (FRD, J33 erratum applied), turned into FLU independently of the YAML file.
J_FRD = np.array([[2.098e-3, 63577.538e-9, -2002.648e-9],
                  [63577.538e-9, 2.102e-3, 286.186e-9],
                  [-2002.648e-9, 286.186e-9, 4.068e-3]])
J_FLU = inertia_flu_from_frd(J_FRD)
VEH = VehicleParams(mass_kg=0.422, inertia_flu_kgm2=tuple(J_FLU.ravel()), gravity_mps2=9.81)


def world_momentum(s: PlantState) -> np.ndarray:
    return Rotation.from_quat(s.q_wb, scalar_first=True).apply(J_FLU @ np.array(s.omega_b))


def energy(s: PlantState) -> float:
    w = np.array(s.omega_b)
    return 0.5 * w @ J_FLU @ w


def tumbling(dt, t_end, omega=(3.0, -2.0, 5.0)):
    q0 = tuple(Rotation.from_rotvec([0.3, -0.2, 0.1]).as_quat(scalar_first=True))
    p = RigidBodyPlant(VEH, dt, PlantState((0.0, 0.0, 1e5), (0.0, 0.0, 0.0), q0, omega))
    for _ in range(int(round(t_end / dt))):
        p.step(0.0, (0.0, 0.0, 0.0))
    return p


def test_inertia_frd_to_flu_flips_the_xy_and_xz_products_only():
    assert J_FLU[0, 1] == -J_FRD[0, 1] and J_FLU[0, 2] == -J_FRD[0, 2] and J_FLU[1, 2] == J_FRD[1, 2]
    assert np.allclose(np.diag(J_FLU), np.diag(J_FRD))


def test_torque_free_body_conserves_world_momentum_and_energy_over_10_s():
    p0 = tumbling(0.001, 0.0)
    p = tumbling(0.001, 10.0)
    l0, l1 = world_momentum(p0.state), world_momentum(p.state)
    # The products of inertia make the body nutate: ω changes a lot, L_w and E must not.
    assert np.linalg.norm(np.array(p.state.omega_b) - np.array(p0.state.omega_b)) > 0.1
    # Tolerance: RK4 at 1 ms with |ω| ≈ 6 rad/s has a global error ~1e-9 relative over 10 s.
    assert np.linalg.norm(l1 - l0) / np.linalg.norm(l0) < 1e-8
    assert abs(energy(p.state) - energy(p0.state)) / energy(p0.state) < 1e-8


def test_free_fall_is_half_g_t_squared():
    p = RigidBodyPlant(VEH, 0.001, PlantState((1.0, 2.0, 100.0), (0.5, 0.0, 0.0), (1, 0, 0, 0), (0, 0, 0)))
    for _ in range(3000):
        p.step(0.0, (0.0, 0.0, 0.0))
    t = 3.0
    # RK4 integrates a quadratic exactly: only rounding remains.
    assert p.state.pos_w == pytest.approx((1.0 + 0.5 * t, 2.0, 100.0 - 0.5 * 9.81 * t * t), abs=1e-9)
    assert p.state.vel_w[2] == pytest.approx(-9.81 * t, abs=1e-9)


def test_rk4_converges_at_fourth_order():
    t_end = 1.0
    ref = tumbling(0.000125, t_end).state
    errs = []
    for dt in (0.008, 0.004, 0.002):
        s = tumbling(dt, t_end).state
        errs.append(np.linalg.norm(np.array(s.omega_b) - np.array(ref.omega_b))
                    + np.linalg.norm(np.array(s.q_wb) - np.array(ref.q_wb)))
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    # Halving the step divides a 4th-order method's error by 2^4 = 16.
    assert all(12.0 < r < 20.0 for r in ratios), ratios


def test_hover_equilibrium_holds():
    p = RigidBodyPlant(VEH, 0.001, PlantState((0.0, 0.0, 1.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
    for _ in range(10000):
        p.step(0.422 * 9.81, (0.0, 0.0, 0.0))
    assert p.state.pos_w == pytest.approx((0.0, 0.0, 1.0), abs=1e-9)


def test_external_force_and_torque_enter_eqs_1_and_3():
    p = RigidBodyPlant(VEH, 0.001, PlantState((0.0, 0.0, 10.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
    p.step(0.422 * 9.81, (0.0, 0.0, 0.0), force_ext_w=(0.422, 0.0, 0.0), torque_ext_b=(0.0, 0.0, 4.068e-4))
    assert p.state.vel_w[0] == pytest.approx(1.0 * 0.001, rel=1e-9)          # a = F/m = 1 m/s²
    w = np.linalg.solve(J_FLU, [0.0, 0.0, 4.068e-4]) * 0.001                  # ω = J⁻¹ d t (ω small)
    np.testing.assert_allclose(p.state.omega_b, w, rtol=1e-4)


def test_negative_thrust_is_clamped_to_zero():
    a = RigidBodyPlant(VEH, 0.001, PlantState((0.0, 0.0, 10.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
    b = RigidBodyPlant(VEH, 0.001, PlantState((0.0, 0.0, 10.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
    for _ in range(100):
        a.step(-5.0, (0, 0, 0))
        b.step(0.0, (0, 0, 0))
    assert a.state == b.state


def test_starts_on_the_ground_and_stays_until_thrust_exceeds_weight():
    p = RigidBodyPlant(VEH, 0.001)
    assert p.on_ground
    for _ in range(500):
        p.step(0.9 * 0.422 * 9.81, (0.01, 0.0, 0.0))
    assert p.state == PlantState.at_rest() and p.on_ground
    for _ in range(500):
        p.step(1.1 * 0.422 * 9.81, (0.0, 0.0, 0.0))
    assert not p.on_ground and p.state.pos_w[2] > 0.0


def test_lands_and_never_sinks_below_the_ground():
    p = RigidBodyPlant(VEH, 0.001, PlantState((0.0, 0.0, 2.0), (0.3, 0.0, 0.0), (1, 0, 0, 0), (0, 0, 0.5)))
    zmin, t_land = 1.0, None
    for k in range(2000):
        p.step(0.0, (0.0, 0.0, 0.0))
        zmin = min(zmin, p.state.pos_w[2])
        if t_land is None and p.on_ground:
            t_land = (k + 1) * 0.001
    assert zmin == 0.0
    assert t_land == pytest.approx(math.sqrt(2 * 2.0 / 9.81), abs=0.0011)   # one step of 1 ms
    assert p.state.vel_w == (0.0, 0.0, 0.0) and p.state.omega_b == (0.0, 0.0, 0.0)


def test_bad_step_is_refused():
    with pytest.raises(ValueError, match="dt_s = 0.0"):
        RigidBodyPlant(VEH, 0.0)


@pytest.mark.parametrize("j,words", [
    ((1e-3, 2e-4, 0, 0, 1e-3, 0, 0, 0, 2e-3), "must be symmetric"),
    ((1e-3, 0, 0, 0, -1e-3, 0, 0, 0, 2e-3), "positive definite"),
    ((1e-3, 0, 0, 0, 1e-3), "9 values"),
    # The paper's J33 as printed: 4.068e-9.
    (tuple(inertia_flu_from_frd(np.where(np.arange(9).reshape(3, 3) == 8, 4.068e-9, J_FRD)).ravel()),
     "triangle inequality"),
])
def test_vehicle_validation_names_field_and_value(j, words):
    with pytest.raises(ConfigError) as e:
        VehicleParams(mass_kg=0.422, inertia_flu_kgm2=tuple(float(x) for x in j), gravity_mps2=9.81)
    assert "VehicleParams.inertia_flu_kgm2" in str(e.value) and words in str(e.value)


def test_mass_must_be_positive():
    with pytest.raises(ConfigError, match=r"VehicleParams.mass_kg = -0.4: must be > 0"):
        VehicleParams(mass_kg=-0.4, inertia_flu_kgm2=VEH.inertia_flu_kgm2, gravity_mps2=9.81)
