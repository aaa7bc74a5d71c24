"""The delay compensation (quad_sosm_control.predictor) against the plant core it must foresee
(quad_sim_node.rigid_body + motors, written separately): the prediction with a perfect model, with a
wrong one, the disturbance observer's convergence, the motor lead, and the guarantees of the switches."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers import CONFIG, sim_params
from quad_bringup import config
from quad_sim_node.motors import MotorSet
from quad_sim_node.rigid_body import PlantState, RigidBodyPlant
from quad_sosm_control import quaternion as qt
from quad_sosm_control.control_api import State, Target
from quad_sosm_control.flatness import FlatPoint
from quad_sosm_control.predictor import Compensated, Predictor, PredictorParams
from quad_sosm_control.tracking import TrackingSosm

SIM = sim_params()
VEH, MOT = SIM.vehicle, SIM.motors
DT = 0.001                       # the plant's step
T_S = 0.013                      # sample interval of the command history (on the plant's grid)
MOCAP, LINK = 0.010, 0.025
RADIO = config.load_controller([CONFIG / "controller_tracking_75hz_radio.yaml"])


def params(**kw) -> PredictorParams:
    base = dict(enabled=True, mocap_latency_s=MOCAP, link_latency_s=LINK, use_measured_link_latency=True, act_time_s=0.0, horizon_max_s=0.1,
                step_s=DT, model_inertia_flu_kgm2=VEH.inertia_flu_kgm2, motor_time_constant_s=MOT.time_constant_s,
                motor_lead_gain_max=1.0, disturbance_observer=False, disturbance_tau_s=0.1,
                disturbance_max_mps2=5.0, thrust_efficiency_tau_s=0.5, thrust_efficiency_bound=1.5)
    base.update(kw)
    return PredictorParams(**base)


def commands(seed: int, n: int) -> list[tuple[float, tuple[float, float, float]]]:
    """n wrenches within every motor's limits: thrust ±15 % about hover, torques up to 20 mN·m."""
    rng = np.random.default_rng(seed)
    hover = VEH.mass_kg * VEH.gravity_mps2
    return [(hover * (1 + 0.15 * rng.uniform(-1, 1)), tuple(0.02 * rng.uniform(-1, 1, 3))) for _ in range(n)]


def fly_plant(vehicle, start: PlantState, cmds, effects, t0: float, t1: float, force=(0.0, 0.0, 0.0)):
    """The plant core and its motors from t0 (motors at cmds[0]) to t1, each command from its effect
    instant (all on the 1 ms grid); the state at every step."""
    plant = RigidBodyPlant(vehicle, DT, start)
    ms = MotorSet(MOT)
    ms.thrust_n = ms.wrench_to_motor_commands(*cmds[0])
    out = {round(t0 / DT): plant.state}
    k = round(t0 / DT)
    while k < round(t1 / DT):
        t = k * DT
        i = max(j for j, e in enumerate(effects) if e <= t + 1e-9)
        ms.set_commands(ms.wrench_to_motor_commands(*cmds[i]))
        ms.step(DT)
        plant.step(*ms.wrench(), force)
        k += 1
        out[k] = plant.state
    return out


def history(pred: Predictor, cmds, sent):
    for (thrust, torque), s in zip(cmds, sent):
        pred.record(thrust, torque, s)


def as_state(p: PlantState) -> State:
    return State(p.pos_w, p.vel_w, p.q_wb, p.omega_b)


START = PlantState((0.0, 0.0, 5.0), (0.8, -0.5, 0.3), qt.normalize((0.97, 0.12, -0.15, 0.1)), (1.5, -1.0, 0.6))
# Commands sent at the captures k T_S (k = -12 … 0) plus the motion capture's latency: in effect 35 ms later.
K = list(range(-12, 1))
SENT = [k * T_S + MOCAP for k in K]
EFFECT = [s + LINK for s in SENT]


def test_perfect_model_predicts_the_plant_after_the_delay():
    """Same continuous model, scheme (RK4, motor output held over each 1 ms step) and step as the plant:
    the prediction over H = 10 + 25 + 6 ms equals the plant's state to floating-point rounding
    (41 steps, |x| ≤ 5: stated 1e-9)."""
    cmds = commands(1, len(K))
    traj = fly_plant(VEH, START, cmds, EFFECT, EFFECT[0], 0.1)
    pred = Predictor(params(), VEH.mass_kg, VEH.gravity_mps2)
    history(pred, cmds, SENT)
    capture = 0.0
    dt = 0.012                                   # H = 35 ms + dt/2 = 41 ms, on the plant's grid
    assert pred.horizon_s(dt) == pytest.approx(0.041)
    got = pred.predict(as_state(traj[0]), capture, dt)
    want = traj[41]
    assert np.allclose(got.pos_enu, want.pos_w, atol=1e-9, rtol=0)
    assert np.allclose(got.vel_enu, want.vel_w, atol=1e-9, rtol=0)
    assert np.allclose(got.q_enu_flu, want.q_wb, atol=1e-9, rtol=0)
    assert np.allclose(got.omega_flu, want.omega_b, atol=1e-9, rtol=0)
    # and the prediction is not the sample: the vehicle moved (≥ 3 cm) and turned over those 41 ms
    assert math.dist(got.pos_enu, traj[0].pos_w) > 0.03


def test_flight_step_errs_within_the_motor_hold_bound():
    """At its flight step (2.5 ms: 17 RK4 steps instead of 41) the prediction differs from the plant only
    by how long the motor output is held: both hold the value at the end of each step, so the plant's
    thrust leads the true exponential by DT/2, the predictor's by h/2. The acceleration differs by at most
    |Ṫ| (h − DT)/2 / m with |Ṫ| ≤ max|T_cmd − T_motor| / τ_m: over H the position error is below
    ½ Δa H² and the velocity error below Δa H (torques likewise, through J⁻¹, into the attitude)."""
    cmds = commands(2, len(K))
    traj = fly_plant(VEH, START, cmds, EFFECT, EFFECT[0], 0.1)
    h = 0.0025
    pred = Predictor(params(step_s=h), VEH.mass_kg, VEH.gravity_mps2)
    history(pred, cmds, SENT)
    got = pred.predict(as_state(traj[0]), 0.0, 0.012)
    H = 0.041
    want = traj[41]
    hover = VEH.mass_kg * VEH.gravity_mps2
    thrust_rate = 2 * 0.15 * hover / MOT.time_constant_s
    da = thrust_rate * 0.5 * (h - DT) / VEH.mass_kg
    assert math.dist(got.vel_enu, want.vel_w) < da * H
    assert math.dist(got.pos_enu, want.pos_w) < 0.5 * da * H * H
    assert math.dist(got.pos_enu, want.pos_w) > 1e-9          # not the same scheme: it does differ


def test_wrong_model_errs_within_the_stated_bound():
    """Vehicle 30 % heavier and with 1.5 × the inertia, the predictor's model nominal. The stated bound
    over the horizon H: the thrust's acceleration is off by Δa_T = T (1/m_model − 1/m_true) and the
    torques' angular acceleration by Δα = |J_model⁻¹ − J_true⁻¹| |τ|; so |Δω| ≤ Δα H, the tilt error
    ≤ ½ Δα H², |Δv| ≤ (Δa_T + (T/m_true) ½ Δα H²) H and |Δp| ≤ ½ that H — first order, with a factor
    1.2 for the products the first order leaves out. Measured against it, and it must be the model
    error that shows: the same prediction on the true vehicle is exact."""
    heavy = dataclasses.replace(VEH, mass_kg=1.3 * VEH.mass_kg,
                                inertia_flu_kgm2=tuple(1.5 * j for j in VEH.inertia_flu_kgm2))
    cmds = commands(3, len(K))
    traj = fly_plant(heavy, START, cmds, EFFECT, EFFECT[0], 0.1)
    pred = Predictor(params(), VEH.mass_kg, VEH.gravity_mps2)
    history(pred, cmds, SENT)
    got = pred.predict(as_state(traj[0]), 0.0, 0.012)
    want = traj[41]
    H = 0.041
    t_max = max(c[0] for c in cmds)
    tau_max = max(np.linalg.norm(c[1]) for c in cmds)
    da_t = t_max * (1 / VEH.mass_kg - 1 / heavy.mass_kg)
    dj = np.linalg.norm(np.linalg.inv(VEH.inertia) - np.linalg.inv(heavy.inertia), 2)
    dalpha = dj * tau_max
    tilt = 0.5 * dalpha * H * H
    dv = 1.2 * (da_t + t_max / heavy.mass_kg * tilt) * H
    assert math.dist(got.omega_flu, want.omega_b) < 1.2 * dalpha * H
    assert qt.angle(qt.mul(qt.conj(got.q_enu_flu), want.q_wb)) < 1.2 * tilt
    assert math.dist(got.vel_enu, want.vel_w) < dv
    assert math.dist(got.pos_enu, want.pos_w) < 0.5 * dv * H
    # the bound is not loose by orders of magnitude: the error is more than a third of it
    assert math.dist(got.vel_enu, want.vel_w) > dv / 3


def test_horizon_is_bounded_and_a_measured_link_latency_replaces_the_configured_one():
    pred = Predictor(params(horizon_max_s=0.03), VEH.mass_kg, VEH.gravity_mps2)
    assert pred.horizon_s(0.0133) == 0.03                           # 10 + 25 + 6.7 ms, cut to 30
    pred = Predictor(params(), VEH.mass_kg, VEH.gravity_mps2)
    assert pred.horizon_s(0.0133) == pytest.approx(MOCAP + LINK + 0.0133 / 2)
    assert pred.set_measured_link_latency(0.04)
    assert pred.effect_delay_s == pytest.approx(MOCAP + 0.04)
    for bad in (math.nan, -0.01, 0.5):
        assert not pred.set_measured_link_latency(bad)
    assert pred.effect_delay_s == pytest.approx(MOCAP + 0.04)       # a refused value changes nothing
    assert pred.set_measured_link_latency(None) and pred.effect_delay_s == pytest.approx(MOCAP + LINK)
    assert Predictor(params(enabled=False), VEH.mass_kg, VEH.gravity_mps2).horizon_s(0.0133) == 0.0


def test_a_vehicle_on_the_ground_is_predicted_on_the_ground():
    """Motors spinning up below the weight: the model alone would predict it falling through the floor."""
    pred = Predictor(params(), VEH.mass_kg, VEH.gravity_mps2, ground_z_enu_m=0.0)
    for k in range(-5, 1):
        pred.record(0.5 * VEH.mass_kg * VEH.gravity_mps2, (0.0, 0.0, 0.0), k * T_S + MOCAP)
    s = State((0.2, 0.1, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert pred.predict(s, 0.0, 0.0133) == s


def _hover_loop(vehicle, pred: Predictor, thrust: float, n: int, force=(0.0, 0.0, 0.0)):
    """The plant held at a constant thrust, level, sampled every T_S and shown to the predictor."""
    start = PlantState((0.0, 0.0, 50.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    cmds = [(thrust, (0.0, 0.0, 0.0))] * (n + 4)
    sent = [(k - 4) * T_S + MOCAP for k in range(n + 4)]
    traj = fly_plant(vehicle, start, cmds, [s + LINK for s in sent], sent[0] + LINK, n * T_S, force)
    history(pred, cmds, sent)
    for k in range(n):
        pred.predict(as_state(traj[round(k * T_S / DT)]), k * T_S, T_S)


def test_observer_finds_the_thrust_efficiency_of_a_heavier_vehicle():
    """Constant thrust, level: the model's acceleration error is exactly (η − η̂) T/m, so each sample moves
    η̂ by k = 1 − e^{−T/τ} of the way: after n samples (n − 1 updates) η̂ = η + (1 − η) e^{−(n−1) T/τ}, with
    η = m_model / m_true. Exact but for RK4 on a constant acceleration (exact) and rounding: 1e-9."""
    heavy = dataclasses.replace(VEH, mass_kg=1.3 * VEH.mass_kg)
    p = params(disturbance_observer=True, thrust_efficiency_tau_s=0.2)
    pred = Predictor(p, VEH.mass_kg, VEH.gravity_mps2)
    n = 40
    _hover_loop(heavy, pred, VEH.mass_kg * VEH.gravity_mps2, n)
    eta = 1 / 1.3
    assert pred.thrust_efficiency == pytest.approx(eta + (1 - eta) * math.exp(-(n - 1) * T_S / 0.2), abs=1e-9)
    assert np.allclose(pred.disturbance_mps2, 0.0, atol=1e-9)     # nothing across the thrust


def test_observer_finds_a_steady_wind_and_the_law_is_told():
    """A 0.2 N push along x on a level vehicle: d̂ = F/m (1 − e^{−(n−1) T/τ}) along x; ``Compensated`` takes it
    off the feed-forward acceleration the law sees."""
    p = params(disturbance_observer=True, disturbance_tau_s=0.1)
    pred = Predictor(p, VEH.mass_kg, VEH.gravity_mps2)
    n = 30
    _hover_loop(VEH, pred, VEH.mass_kg * VEH.gravity_mps2, n, force=(0.2, 0.0, 0.0))
    expect = 0.2 / VEH.mass_kg * (1 - math.exp(-(n - 1) * T_S / 0.1))
    assert np.allclose(pred.disturbance_mps2, (expect, 0.0, 0.0), atol=1e-9)
    assert pred.thrust_efficiency == pytest.approx(1.0, abs=1e-9)
    seen = []

    class Probe:
        name = "probe"

        def reset(self):
            pass

        def step(self, s, target, dt):
            seen.append(target.point.acc_enu)
            from quad_sosm_control.control_api import Wrench
            return Wrench(4.0, (0.0, 0.0, 0.0))
    c = Compensated(Probe(), pred)
    c.step(State((0.0, 0.0, 50.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
           Target(FlatPoint((0.0, 0.0, 50.0), acc_enu=(0.5, 0.0, 0.0))), T_S, stamp_s=n * T_S)
    assert seen[0][0] == pytest.approx(0.5 - pred.disturbance_mps2[0], abs=1e-12)


@pytest.mark.parametrize("g_max", [5.0, 1.5])
def test_motor_lead_reaches_the_wrench_within_one_hold_on_the_plant_motors(g_max):
    """Motors at T0, the law asks T1, held T_S: the led command u = T0 + g (T1 − T0), g = min(g_max,
    1/(1 − e^{−T_S/τ})), brings the plant's first-order motors to T0 + g (1 − e^{−T_S/τ}) (T1 − T0) at
    the end of the hold: to T1 when g_max allows (dead beat on the model)."""
    tau = MOT.time_constant_s
    pred = Predictor(params(motor_lead_gain_max=g_max), VEH.mass_kg, VEH.gravity_mps2)
    t0, t1 = 4.0, 5.0
    pred.record(t0, (0.0, 0.0, 0.0), -T_S)                 # in effect long before: the motors are at it
    u, _ = pred.lead(t1, (0.0, 0.0, 0.0), 0.0 - MOCAP - LINK, T_S)    # takes effect at t = 0
    ms = MotorSet(MOT)
    ms.thrust_n = ms.wrench_to_motor_commands(t0, (0.0, 0.0, 0.0))
    ms.set_commands(ms.wrench_to_motor_commands(u, (0.0, 0.0, 0.0)))
    for _ in range(round(T_S / DT)):
        ms.step(DT)
    g = min(g_max, 1 / (1 - math.exp(-T_S / tau)))
    assert u == pytest.approx(t0 + g * (t1 - t0), rel=1e-12)
    assert ms.wrench()[0] == pytest.approx(t0 + g * (1 - math.exp(-T_S / tau)) * (t1 - t0), rel=1e-9)
    if g_max == 5.0:
        assert ms.wrench()[0] == pytest.approx(t1, rel=1e-9)


def test_switched_off_the_compensation_is_the_law_bit_for_bit():
    """Predictor disabled, lead 1, no observer: the wrapped tracking law commands exactly what it
    commands alone (today's tracking behaviour stays reproducible)."""
    ctrl = config.load_controller([CONFIG / "controller_tracking_75hz.yaml"])
    pp = ctrl.tracking.predictor
    assert not pp.enabled and pp.motor_lead_gain_max == 1.0
    alone = TrackingSosm(ctrl.gains, ctrl.tracking)
    wrapped = Compensated(TrackingSosm(ctrl.gains, ctrl.tracking), Predictor(pp, 0.422, 9.81))
    rng = np.random.default_rng(4)
    for k in range(50):
        s = State(tuple(rng.normal(0, 0.1, 3) + (0, 0, 1)), tuple(rng.normal(0, 0.2, 3)),
                  qt.normalize(tuple(rng.normal(0, 0.05, 4) + (1, 0, 0, 0))), tuple(rng.normal(0, 0.3, 3)))
        tgt = Target(FlatPoint((0.1, 0.0, 1.0), (0.2, 0.0, 0.0), (0.0, 0.3, 0.0), (0.1, 0.0, 0.0)))
        a, b = alone.step(s, tgt, 1 / 75), wrapped.step(s, tgt, 1 / 75)
        wrapped.record(b.thrust_n, b.torque_flu)
        assert (a.thrust_n, a.torque_flu) == (b.thrust_n, b.torque_flu)
    assert wrapped.lookahead_s(1 / 75) == 0.0


def test_the_radio_gain_set_is_compensated_as_stated():
    pp = RADIO.tracking.predictor
    assert pp.enabled and pp.link_latency_s == 0.025 and pp.mocap_latency_s == 0.010
    assert RADIO.input.twist_angular_frame == "world"


def test_flight_core_takes_a_measured_link_latency_in_tracking_mode_only():
    from quad_sosm_control.flight_core import FlightCore
    core = FlightCore(RADIO)
    dt = 1 / 75
    assert core.compensated.lookahead_s(dt) == pytest.approx(MOCAP + LINK + dt / 2)
    assert core.set_link_latency(0.04)
    assert core.compensated.lookahead_s(dt) == pytest.approx(MOCAP + 0.04 + dt / 2)
    assert not core.set_link_latency(math.inf)
    assert core.set_link_latency(None) and core.compensated.lookahead_s(dt) == pytest.approx(MOCAP + LINK + dt / 2)
    paper = FlightCore(config.load_controller([CONFIG / "controller_flight_75hz.yaml"]))
    assert paper.compensated is None and not paper.set_link_latency(0.04)      # paper mode stays the paper


def test_the_bridges_measured_link_latency_reaches_the_predictor_through_vehicle_state():
    """vehicle_state.link_latency_s (the bridge's TIMESYNC RTT / 2) replaces the configured latency while
    `use_measured_link_latency`; an impossible value falls back to the configured one and is counted;
    with the switch off the configured value stays."""
    import dataclasses as dc
    from quad_sosm_control.flight_core import FlightCore
    from quad_sosm_control.safety import VehicleState

    def vs(latency):
        return VehicleState(stamp_s=1.0, heartbeat_age_s=0.2, stage_armed=False, stage_state="STANDBY",
                            arm_ack_pending=False, battery_v=12.4, link_latency_s=latency, killed=False)
    core = FlightCore(RADIO)
    pr = core.compensated.predictor
    core.on_vehicle_state(vs(None), 1.0)
    assert pr.link_latency_s == LINK                            # nothing measured yet: the file's value
    core.on_vehicle_state(vs(0.0371), 1.1)
    assert pr.link_latency_s == 0.0371
    core.on_vehicle_state(vs(5.0), 1.2)                          # beyond the predictor's 0.3 s
    assert pr.link_latency_s == LINK and core.refused_link_latencies == 1
    off = RADIO.tracking.predictor
    core = FlightCore(dc.replace(RADIO, tracking=dc.replace(RADIO.tracking, predictor=dc.replace(
        off, use_measured_link_latency=False))))
    core.on_vehicle_state(vs(0.0371), 1.0)
    assert core.compensated.predictor.link_latency_s == LINK


def test_fused_rk4_step_is_bit_identical_to_the_step_of_the_derivative():
    """The fused RK4 (issue 14: the prediction's cost) against RK4 of ``_deriv`` as written out
    (``_rk4_reference``), on random states, wrenches, disturbances and steps: equal to the last bit,
    so that the compensated flights (and the bags replayed with --expect-identical) do not move."""
    rng = np.random.default_rng(14)
    pred = Predictor(params(), VEH.mass_kg, VEH.gravity_mps2)
    for _ in range(300):
        q = rng.normal(size=4)
        x = [*rng.normal(size=3), *rng.normal(size=3), *(q / np.linalg.norm(q)), *rng.normal(scale=3.0, size=3)]
        x = [float(v) for v in x]
        thrust, tau = float(rng.uniform(0.0, 12.0)), tuple(float(v) for v in rng.normal(scale=0.05, size=3))
        d, h = tuple(float(v) for v in rng.normal(size=3)), float(rng.uniform(1e-4, 0.01))
        assert pred._rk4(x, thrust, tau, h, d) == pred._rk4_reference(x, thrust, tau, h, d)
