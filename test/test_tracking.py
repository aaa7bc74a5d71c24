"""Tracking mode and the baselines (cores, no ROS): reference derivatives and the flatness map
against finite differences, the short-way attitude error and its hysteresis, the σ bound, each
controller's step against values derived by hand, and closed loops on the benchmark's world."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers import CONFIG, mission_params, sim_params
from quad_bringup import config
from quad_bringup import control_bench as cb
from quad_bringup.flight_offline import OfflineFlight
from quad_common.config import from_params
from quad_common.params_file import node_params
from quad_sosm_control import flatness
from quad_sosm_control import quaternion as qt
from quad_sosm_control.baselines import CascadedPid, LeeParams, LeeSe3, PaperSosm, PidParams
from quad_sosm_control.control_api import AttitudeTarget, State, Target
from quad_sosm_control.flatness import FlatPoint
from quad_sosm_control.tracking import TrackingSosm
from quad_sosm_control.trajectories import Circle, FigureEight, Phase

G = 9.81
TRACKING = config.load_controller([CONFIG / "controller_tracking_75hz.yaml", CONFIG / "controller_sim.yaml"])  # no bridge
BENCH = CONFIG / "control_bench.yaml"
LEVEL = (1.0, 0.0, 0.0, 0.0)


def fd(f, t, h=1e-4):
    return (np.asarray(f(t + h)) - np.asarray(f(t - h))) / (2 * h)


@pytest.mark.parametrize("traj", [Circle((0.0, 0.0, 1.0), 0.5, 1.0, 1.0, climb_mps=0.2),
                                  FigureEight((0.0, 0.0, 1.0), 0.75, 0.2, 5.0)])
@pytest.mark.parametrize("t", [0.3, 0.9, 2.7, 7.1])     # inside and after the ramp-in
def test_trajectory_derivatives_match_finite_differences(traj, t):
    p = traj.at(t)
    assert np.allclose(p.vel_enu, fd(lambda s: traj.at(s).pos_enu, t), atol=1e-6)
    assert np.allclose(p.acc_enu, fd(lambda s: traj.at(s).vel_enu, t), atol=1e-5)
    assert np.allclose(p.jerk_enu, fd(lambda s: traj.at(s).acc_enu, t), atol=1e-4)


def test_ramp_in_starts_at_rest_and_reaches_the_rate():
    ph = Phase(2 * math.pi, 1.0)
    assert ph.at(0.0) == (0.0, 0.0, 0.0, 0.0)
    phi, w, dw, _ = ph.at(1.0)
    assert w == pytest.approx(2 * math.pi) and dw == pytest.approx(0.0, abs=1e-12)
    assert phi == pytest.approx(math.pi)              # ∫ over the smoothstep: half of ω T
    assert ph.at(3.0)[0] == pytest.approx(math.pi + 4 * math.pi)


def _desired_along(traj, t):
    p = traj.at(t)
    return flatness.desired(p, (p.acc_enu[0], p.acc_enu[1], p.acc_enu[2] + G))


@pytest.mark.parametrize("t", [0.5, 1.3, 2.2, 3.9])
def test_flatness_body_rate_is_the_time_derivative_of_the_desired_attitude(t):
    """Ω_d from the map against R_dᵀ Ṙ_d from finite differences of q_d(t) along a 1 Hz circle, and the
    roll/pitch part against Mellinger & Kumar's closed form."""
    traj = Circle((0.0, 0.0, 1.0), 0.5, 1.0, 1.0)
    q, w, z, n = _desired_along(traj, t)
    h = 1e-5
    qa, qb = _desired_along(traj, t - h)[0], _desired_along(traj, t + h)[0]
    dq = qt.mul(qt.conj(qa), qb)
    s = math.sqrt(sum(x * x for x in dq[1:]))
    w_fd = [x / s * qt.angle(dq) / (2 * h) for x in dq[1:]]
    assert np.allclose(w, w_fd, atol=1e-5)
    p = traj.at(t)
    acc = np.array(p.acc_enu) + [0, 0, G]
    zd = acc / np.linalg.norm(acc)
    assert np.allclose(qt.rotate(q, (0.0, 0.0, 1.0)), zd, atol=1e-12)      # thrust along a_c
    R = np.array(qt.to_rotmat(q))
    j = np.array(p.jerk_enu)
    hw = (j - zd.dot(j) * zd) / np.linalg.norm(acc)
    # the map is differentiated over ±20 µs: O(ε²) < 1e-7 rad/s
    assert w[0] == pytest.approx(-hw.dot(R[:, 1]), abs=1e-6) and w[1] == pytest.approx(hw.dot(R[:, 0]), abs=1e-6)
    assert R[0, 1] == pytest.approx(0.0, abs=1e-12)     # heading ψ = 0: body y ⊥ x_c (x_d is x_c projected)


def test_yaw_rate_of_a_pure_heading_change():
    p = FlatPoint((0.0, 0.0, 1.0), yaw_rad=0.3, yaw_rate_rps=0.7)
    q, w, _, _ = flatness.desired(p, (0.0, 0.0, G))
    assert np.allclose(q, (math.cos(0.15), 0.0, 0.0, math.sin(0.15)), atol=1e-12)
    assert np.allclose(w, (0.0, 0.0, 0.7), atol=1e-7)


# --- short way, hysteresis, σ ------------------------------------------------------------------

def test_short_way_flips_only_beyond_the_hysteresis_and_resets_sigma():
    c = TrackingSosm(TRACKING.gains, TRACKING.tracking)
    h = TRACKING.tracking.short_way_hysteresis
    q = (1.0, 0.0, 0.0, 0.0)
    # q_d at q0e = <q_d, q> slightly negative: inside the band, kept as it is (the long way, briefly)
    near = (-0.5 * h, math.sqrt(1 - 0.25 * h * h), 0.0, 0.0)
    assert c.short_way(q, near) == near and c.flips == 0
    c.sosm._sigma = [3.0, 3.0, 3.0]
    far = (-2 * h, math.sqrt(1 - 4 * h * h), 0.0, 0.0)
    assert c.short_way(q, far) == tuple(-x for x in far) and c.flips == 1
    assert c.sosm.sigma == (0.0, 0.0, 0.0)                 # σ belonged to the other way round
    # noise around q0e = 0 (±h/2) never flips it back and forth
    rng = np.random.default_rng(1)
    for _ in range(2000):
        x = rng.uniform(-0.5 * h, 0.5 * h)
        c.short_way(q, (x, math.sqrt(1 - x * x), 0.0, 0.0))
    assert c.flips == 1


def test_sigma_stays_within_its_bound():
    g = dataclasses.replace(TRACKING.gains, sigma_max=0.05)
    c = TrackingSosm(g, TRACKING.tracking)
    tilted = qt.from_axis_angle((1.0, 0.0, 0.0), 0.3)
    for _ in range(500):                                   # a constant error: sgn(S_q) never changes
        c.step(State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), tilted, (0.0, 0.0, 0.0)),
               Target(FlatPoint((0.0, 0.0, 1.0))), 1 / 75)
    assert max(abs(s) for s in c.sosm.sigma) == pytest.approx(0.05)


# --- one step of each controller against hand-derived values ------------------------------------

def test_tracking_step_by_hand():
    gains, tp = TRACKING.gains, TRACKING.tracking
    c = TrackingSosm(gains, tp)
    s = State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0))
    e = 0.05                                   # inside the integral zone
    tgt = Target(FlatPoint((e, 0.0, 1.0)))
    w1 = c.step(s, tgt, 0.0)
    # a_c = (K_p,x e, 0, g): level body -> T = m g; q_d tilts body z toward +x about +y by
    # θ = atan(K_p,x e / g); the first step is t0 of eq. 15: S_q = 0, τ = 0
    theta = math.atan2(e * tp.kp_diag[0], G)
    assert w1.thrust_n == pytest.approx(gains.mass_kg * G)
    assert np.allclose(w1.q_d_enu_flu, (math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0), atol=1e-12)
    assert w1.torque_flu == (0.0, 0.0, 0.0)
    dt = 1 / 75
    w2 = c.step(s, tgt, dt)
    # second step: the integral adds K_i e dt, θ2 = atan((K_p e + K_i e dt)/g); q_e = vec(q_d* ⊗ q)
    # in frame A = (0, sin θ/2, 0) (FLU y is −A y); S = α q_e; S_d = S(t0) e^{−k dt} (eq. 15);
    # S_q = S − S_d; σ = dt sgn(S_q); τ_A = −K_d (S_q + γ σ); FLU y = −A y
    theta2 = math.atan2(e * tp.kp_diag[0] + tp.ki_diag[0] * e * dt, G)
    sq = gains.alpha * (math.sin(theta2 / 2) - math.sin(theta / 2) * math.exp(-gains.k_sd * dt))
    assert w2.torque_flu[1] == pytest.approx(gains.kd_diag[1] * (sq + gains.gamma_diag[1] * dt), rel=1e-12)
    assert w2.torque_flu[0] == 0.0 and w2.torque_flu[2] == 0.0
    assert w2.torque_flu[1] > 0                 # pitch toward +x: positive about FLU y


def test_lee_step_by_hand():
    p = from_params(LeeParams, node_params(BENCH, "lee_se3"))
    c = LeeSe3(p)
    w = c.step(State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0)), Target(FlatPoint((0.2, 0.0, 1.0))), 0.0)
    theta = math.atan2(0.2 * p.kx[0], G)
    # f = m (k_x e + g e_z); T = f·b3 = m g; R = I, R_d = R_y(θ): e_R = (0, −sin θ, 0); M = −k_R e_R
    assert w.thrust_n == pytest.approx(p.mass_kg * G)
    kR_y = p.kr_rad_s2[1] * p.inertia_flu_kgm2[4]
    assert np.allclose(w.torque_flu, (0.0, kR_y * math.sin(theta), 0.0), atol=1e-12)
    # gyroscopic term alone: Ω = (0, 0, 1) about z with no error -> Ω × JΩ (J has products of inertia)
    rate = (0.0, 0.0, 1.0)
    w = c.step(State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), LEVEL, rate),
               Target(FlatPoint((0.0, 0.0, 1.0)), AttitudeTarget(LEVEL, rate, 4.0)), 0.0)
    J = np.array(p.inertia_flu_kgm2).reshape(3, 3)
    om = np.array(rate)
    assert np.allclose(w.torque_flu, np.cross(om, J @ om) - J @ np.cross(om, om), atol=1e-15)


def test_pid_step_by_hand():
    p = from_params(PidParams, node_params(BENCH, "cascaded_pid"))
    c = CascadedPid(p)
    w = c.step(State((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0)), Target(FlatPoint((0.0, 0.1, 1.0))), 0.0)
    # v_sp = P_pos e = (0, 0.1 P, 0); a = P_vel v_sp; body z toward +y: a roll about −x by φ
    a_y = p.vel_p[1] * p.pos_p[1] * 0.1
    phi = math.atan2(a_y, G)
    # q_e = q* ⊗ q_d = q_d (q = 1): ω_sp,x = 2 q_e,x P_att = −2 sin(φ/2) P_att; τ = P_rate ω_sp (dt = 0)
    assert w.thrust_n == pytest.approx(p.mass_kg * G)
    assert w.torque_flu[0] == pytest.approx(p.rate_p[0] * (-2 * math.sin(phi / 2) * p.att_p[0]), rel=1e-12)
    assert w.torque_flu[1] == pytest.approx(0.0, abs=1e-15)


def test_paper_sosm_adapter_is_eq_38_and_44():
    gains = config.load_gains(CONFIG / "controller_flight_75hz.yaml")
    c = PaperSosm(gains)
    w = c.step(State((0.1, 0.0, 0.9), (0.2, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0)), Target(FlatPoint((0.0, 0.0, 1.0))), 0.0)
    # frame I: x same, z down: z − z_d = −0.9 + 1 = 0.1; ż = 0. Eq. 44: T = m (l2·0.1 + g)
    assert w.thrust_n == pytest.approx(gains.mass_kg * (gains.l2 * 0.1 + gains.gravity_mps2))
    # eq. 38 pitch (A y) = k̄1 ẋ + k̄2 (x − x_d), τ_a = 0 at t0; FLU y = −A y
    tp2 = gains.k1_bar * 0.2 + gains.k2_bar * 0.1
    assert w.torque_flu == pytest.approx((0.0, -tp2, 0.0), abs=1e-15)


# --- closed loops on the benchmark's world ------------------------------------------------------

@pytest.fixture(scope="module")
def bench_world():
    b, world = cb.load(BENCH, CONFIG)
    return b, world, {s.name: s for s in cb.scenarios(b, world)}


def test_tracking_mode_follows_the_0_3hz_circle(bench_world):
    b, world, scs = bench_world
    r = cb.run(TrackingSosm(TRACKING.gains, TRACKING.tracking), scs["circle_0.3hz"], world, b, 1)
    # The target, 1.5 cm RMS after the ramp-in period (measured 0.9 cm: 75 Hz, 10 ms latency,
    # 30 ms motor lag, mocap noise). The paper's own law flies the same circle ~0.7 m off.
    assert not r["crashed"] and r["rms_m"] < 0.015 and abs(r["radius_m"] - 0.5) < 0.01
    paper = cb.run(PaperSosm(config.load_gains(CONFIG / "controller_flight_75hz.yaml")), scs["circle_0.3hz"],
                   world, b, 1)
    assert paper["rms_m"] > 0.3


def test_tracking_mode_step_meets_overshoot_and_settling(bench_world):
    b, world, scs = bench_world
    r = cb.run(TrackingSosm(TRACKING.gains, TRACKING.tracking), scs["step_1m"], world, b, 2)
    assert r["overshoot_pct"] <= 2.0 and r["settling_s"] <= 1.5         # the targets


def test_flight_core_in_tracking_mode_flies_the_standard_mission():
    """The node's core (supervisor, take-off, setpoints, landing) in tracking mode: the mission
    succeeds; its slow circle is flown within 3 cm RMS (measured 0.2: the trajectory's accelerations
    make a quintic Hermite, fed forward) where the paper's mode lags 19 cm. Hover is looser than in
    paper mode (3.5 cm RMS, 9 cm max, measured): this file keeps the constant-speed take-off ramp, which
    stops dead at 0.5 m/s, and tracking mode, which follows the ramp's velocity, overshoots it (the
    smooth profile: 0.3 cm, test_flight_core_with_the_compensated_set_...)."""
    f = OfflineFlight(sim_params(), TRACKING)
    s = f.fly_mission(mission_params()).summary()
    assert s["result"] == "success", s
    ph = {p["name"]: p for p in s["phases"]}
    assert ph["hover"]["rms_m"] < 0.05 and ph["circle"]["rms_m"] < 0.03
    for n in ("waypoint_1", "waypoint_2", "waypoint_3", "waypoint_4"):
        assert ph[n]["final_m"] < 0.02, n


def test_the_margin_check_covers_the_tracking_sets():
    """quadfly gains check on the tracking mode's own loop (its position loop, not eq. 38)."""
    from quad_bringup import margins
    plant = config.load_plant(CONFIG / "paper_vehicle.yaml")
    motors = config.load_sim_node([CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml"]).motors
    spec = margins.LoopSpec(75.0, 0.01, plant.vehicle, motors)          # 30 ms motor lag
    res = margins.analyse(spec, TRACKING.gains, TRACKING.tracking)
    assert res["stable"] and res["min_damping_ratio"] > 0.3              # measured 0.37
    fast = dataclasses.replace(TRACKING.gains, kd_diag=tuple(4 * k for k in TRACKING.gains.kd_diag))
    assert not margins.analyse(spec, fast, TRACKING.tracking)["stable"]  # K_d x4 is past the edge (x2.8)


# --- the realistic world: radio 25 ± 5 ms, 1 % loss, and the delay-compensated gain set ----------------

RADIO_FILE = CONFIG / "controller_tracking_75hz_radio.yaml"


def _compensated(link_latency_s=None):
    comp = cb.controllers(BENCH, CONFIG / "controller_tracking_75hz.yaml", CONFIG / "controller_flight_75hz.yaml",
                          RADIO_FILE, 0.025 if link_latency_s is None else link_latency_s)
    return comp["sosm_tracking_pred"]


def test_compensated_tracking_follows_the_0_3hz_circle_in_the_realistic_world(bench_world):
    """The issue's target, ≤ 1.5 cm RMS after the ramp-in (measured 0.5 cm over 3 seeds: the predictor takes
    the 35 ms of latency and the half sample out, the lead the motors' 30 ms; the rest is noise and the
    ± 5 ms the predictor does not know). Today's set in the same world: ~1 cm, and Lee SE(3) with its
    10 ms gains loses the vehicle."""
    b, world, scs = bench_world
    link = cb.world_link(b, "realistic")
    r = cb.run(_compensated(), scs["circle_0.3hz"], world, b, 1, link)
    assert not r["crashed"] and r["rms_m"] < 0.015 and abs(r["radius_m"] - 0.5) < 0.01
    lee = cb.run(LeeSe3(from_params(LeeParams, node_params(BENCH, "lee_se3"))), scs["circle_0.3hz"], world, b, 1, link)
    assert lee["crashed"]


def test_compensated_tracking_step_meets_overshoot_and_settling_in_the_realistic_world(bench_world):
    """The issue's targets: ≤ 2 % overshoot, 2 % settling ≤ 1.5 s (measured 1.2 %, 1.40 s)."""
    b, world, scs = bench_world
    r = cb.run(_compensated(), scs["step_1m"], world, b, 2, cb.world_link(b, "realistic"))
    assert not r["crashed"] and r["overshoot_pct"] <= 2.0 and r["settling_s"] <= 1.5


def test_flight_core_with_the_compensated_set_flies_the_standard_mission_behind_the_radio():
    """The node's core with the radio gain set, the commands through the realistic world's radio (25 ± 5 ms,
    1 % loss; quad_bringup.radio): the mission succeeds, the slow circle within 3 cm RMS (the issue's HIL
    target; measured 0.6 cm), the smooth take-off (acceleration continuous, at rest at 1 m) overshoots
    the hover height by < 2 cm (measured 0.2; the constant-speed ramp that stops dead at 0.5 m/s: 9.3 cm in
    tracking mode without the radio). The sim publishes the angular velocity in world frame, as
    vrpn_mocap does and as this file expects."""
    from quad_bringup.radio import Link
    f = OfflineFlight(sim_params(twist_angular_frame="world"), config.load_controller([RADIO_FILE, CONFIG / "controller_sim.yaml"]),
                      link=Link(0.025, 0.005, 0.01), seed=1)
    s = f.fly_mission(mission_params()).summary()
    assert s["result"] == "success", s
    ph = {p["name"]: p for p in s["phases"]}
    assert ph["circle"]["rms_m"] < 0.03 and ph["hover"]["rms_m"] < 0.02           # measured 0.61 and 0.70 cm
    t = np.array(f.log.t_s)
    z = np.array(f.log.pos_enu)[:, 2]
    hover = (t >= ph["takeoff"]["start_s"]) & (t <= ph["hover"]["start_s"] + ph["hover"]["duration_s"])
    assert z[hover].max() < 1.02
    assert f.radio.lost > 0                                                         # the radio did lose commands
    # its waypoints are flown to along the smooth setpoint profile: at most 13° of tilt (measured; the stepped
    # reference asks this stiff loop for 52°), each settled within 1 cm by the end of its hold
    q = np.array(f.log.q_enu_flu)
    assert np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1))).max() < 20.0
    assert all(ph[f"waypoint_{i}"]["final_m"] < 0.01 for i in range(1, 5))
