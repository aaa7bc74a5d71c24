"""One law, not two: the batched engine (quad_batch.kernel, compiled) against the scalar cores on the
same flights.

The oracle (batch_oracle.fly_scalar) flies a FlightSpec on Simulator (rigid_body, motors, mocap,
disturbances), the bridge's Mixer and the control_api controllers, in the loop of
``quadfly bench control``; test_oracle_is_the_bench_harness pins it to control_bench.run itself.

Metric: for every controller step of the flight (one row per released motion-capture sample), the
largest absolute difference over every column of the trace — time [s], true position [m], velocity
[m/s], attitude quaternion, body rate [rad/s], reference position [m], commanded thrust [N] and
torque [N·m], the sample's stamp [s] and measured position [m], the four motor thrusts [N] — must be
<= 1e-9, with the same number of rows and the same crash outcome. The kernel repeats the cores'
operations in their order (kernel docstring), so the observed difference is 0.

Adding a feature to a scalar core (the delay stream's predictor, a feed-forward) is a kernel change
plus a case in CASES; quad_batch.spec refuses a parameter set with fields the kernel does not know.
"""
from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from batch_oracle import fly_scalar, target_function
from helpers import CONFIG
from quad_batch import engine, kernel as K
from quad_batch.spec import FlightSpec, PaperLoop, ScenarioSpec, nominal_mixer, pack_controller
from quad_bringup import control_bench as cb
from quad_common.config import ConfigError
from quad_sosm_control.references import PaperLoopParams
from quad_sosm_control.tracking import TrackingParams, TrackingSosm
from quad_sosm_control.trajectories import Circle, FigureEight, Step

TOL = 1e-9
BENCH, WORLD = cb.load(CONFIG / "control_bench.yaml", CONFIG)
WORLD = dataclasses.replace(WORLD, command_timeout_s=BENCH.hold_command_timeout_s)
# the ideal_10ms world's controllers (no radio); the compensated ones (*_pred) have no kernel
CONTROLLERS = {n: c for n, c in cb.controllers(
    CONFIG / "control_bench.yaml", CONFIG / "controller_tracking_75hz.yaml", CONFIG / "controller_flight_75hz.yaml",
    CONFIG / "controller_tracking_75hz_radio.yaml", cb.world_link(BENCH, "ideal_10ms").latency_s).items()
    if not n.endswith("_pred")}


def with_params(ctrl, **fields):
    """The controller with some fields of its parameter set changed (a fresh instance)."""
    if isinstance(ctrl, TrackingSosm):
        return TrackingSosm(ctrl.gains, dataclasses.replace(ctrl.params, **fields))
    return type(ctrl)(dataclasses.replace(ctrl.p, **fields))


CONTROLLERS.update({f"{n}:tilt_yaw": with_params(CONTROLLERS[n], attitude_construction="tilt_yaw")
                    for n in ("sosm_tracking", "lee_se3", "cascaded_pid")})
S0 = tuple(BENCH.start_enu_m)
R = BENCH.circle_radius_m
CENTER = (S0[0] - R, S0[1], S0[2])


def scenario(name: str, duration_s: float = 3.0) -> ScenarioSpec:
    if name == "step":
        return ScenarioSpec(name, Step(S0, BENCH.step_m), 1.0, duration_s, 0.0, BENCH.crash_error_m)
    if name == "circle_1hz":
        return ScenarioSpec(name, Circle(CENTER, R, 1.0, 1.0), 1.0, duration_s, 1.0, BENCH.crash_error_m)
    if name == "helix":
        return ScenarioSpec(name, Circle(CENTER, R, 0.3, 1 / 0.3, 0.2), 1.0, duration_s, 1.0, BENCH.crash_error_m)
    if name == "figure_eight":
        return ScenarioSpec(name, FigureEight(S0, BENCH.figure_eight_radius_m, 0.2, 5.0), 1.0, duration_s, 1.0,
                            BENCH.crash_error_m)
    if name == "paper_loop":
        lp = PaperLoopParams(rise_height_m=BENCH.loop_start_height_m, loop_start_s=0.5, loop_rate_hz=5.0,
                             loop_count=2, loop_axis="x", recover_height_m=BENCH.loop_recover_height_m)
        hover = WORLD.vehicle.mass_kg * WORLD.vehicle.gravity_mps2
        return ScenarioSpec(name, PaperLoop(lp, (S0[0], S0[1], BENCH.loop_start_height_m), hover), 1.0, duration_s,
                            0.0, math.inf)
    raise KeyError(name)


def world(seed=1, **changes):
    """The bench's world with changes: vehicle=/motors=/mocap=/disturbances= dicts of field values."""
    w = dataclasses.replace(WORLD, mocap=dataclasses.replace(WORLD.mocap, seed=seed))
    for part, fields in changes.items():
        w = dataclasses.replace(w, **{part: dataclasses.replace(getattr(w, part), **fields)})
    return w


def com_shifted(w, dx, dy):
    m = w.motors
    pos = tuple(v - (dx if k % 2 == 0 else dy) for k, v in enumerate(m.positions_flu_m))
    return dataclasses.replace(w, motors=dataclasses.replace(m, positions_flu_m=pos))


J = WORLD.vehicle.inertia_flu_kgm2
CASES = {    # id: (controller, scenario, world, thrust gain)
    **{f"{c}-{s}": (c, s, world(), None) for c in CONTROLLERS if ":" not in c
       for s in ("step", "circle_1hz", "paper_loop")},
    # attitude_construction tilt_yaw (flatness.attitude_tilt_yaw)
    "tracking-tilt_yaw-circle": ("sosm_tracking:tilt_yaw", "circle_1hz", world(17), None),
    "tracking-tilt_yaw-eight": ("sosm_tracking:tilt_yaw", "figure_eight", world(18), None),
    "lee-tilt_yaw-helix": ("lee_se3:tilt_yaw", "helix", world(19), None),
    "pid-tilt_yaw-eight": ("cascaded_pid:tilt_yaw", "figure_eight", world(20), None),
    "tracking-figure_eight": ("sosm_tracking", "figure_eight", world(2), None),
    "lee-helix": ("lee_se3", "helix", world(3), None),
    "tracking-heavy": ("sosm_tracking", "helix", world(4, vehicle={"mass_kg": 0.422 * 1.3}), None),
    "pid-inertia": ("cascaded_pid", "figure_eight", world(5, vehicle={"inertia_flu_kgm2": tuple(1.5 * x for x in J)}),
                    None),
    "tracking-gust": ("sosm_tracking", "circle_1hz", world(6, disturbances={
        "gust_force_w_n": (1.0, -0.5, 0.2), "gust_start_s": 1.5, "gust_duration_s": 0.7,
        "force_w_n": (0.1, 0.0, 0.0), "torque_b_nm": (0.0, 0.001, 0.0)}), None),
    "paper-dropouts": ("sosm_paper", "step", world(7, mocap={"dropout_probability": 0.1, "outage_start_s": 2.0,
                                                           "outage_duration_s": 0.15, "jitter_s": 0.004}), None),
    "lee-latency-rate": ("lee_se3", "figure_eight", world(8, mocap={"latency_s": 0.031, "rate_hz": 113.0}), None),
    "tracking-com-thrustmap": ("sosm_tracking", "step", com_shifted(world(9), 0.01, -0.006), (1.02, 0.97, 1.01, 0.99)),
    "pid-instant-motors-no-noise": ("cascaded_pid", "circle_1hz", world(10, motors={"time_constant_s": 0.0}, mocap={
        "position_noise_m": 0.0, "attitude_noise_rad": 0.0, "velocity_noise_mps": 0.0,
        "angular_velocity_noise_rps": 0.0, "jitter_s": 0.0}), None),
    "paper-ground-crash": ("sosm_paper", "step", world(11), None),   # scenario below: a step into the ground
    "tracking-error-crash": ("sosm_tracking", "circle_1hz", world(12, mocap={"latency_s": 0.09}), None),
    # the motion-capture driver: body-frame ω released at once (the model before vrpn_mocap's), a
    # server faster than the driver's poll (bursts of two), server stamps (the harness uses the capture time)
    "tracking-body-omega-no-poll": ("sosm_tracking", "figure_eight", world(14, mocap={
        "twist_angular_frame": "body", "driver_poll_hz": 0.0}), None),
    "lee-bursts": ("lee_se3", "circle_1hz", world(15, mocap={"rate_hz": 240.0, "driver_poll_hz": 100.0}), None),
    "pid-slow-poll-server-stamps": ("cascaded_pid", "step", world(16, mocap={
        "driver_poll_hz": 30.0, "stamps": "server", "server_clock_offset_s": 12.5}), None),
}


def spec_of(case: str) -> FlightSpec:
    ctrl, scen, w, gain = CASES[case]
    sc = scenario(scen)
    if case == "paper-ground-crash":
        sc = dataclasses.replace(sc, source=Step(S0, (0.0, 0.0, -2.0)))
    if case == "tracking-error-crash":
        sc = dataclasses.replace(sc, crash_error_m=0.15)
    return FlightSpec(CONTROLLERS[ctrl], w, sc, nominal_mixer(WORLD), gain or (1.0, 1.0, 1.0, 1.0))


@pytest.mark.parametrize("case", sorted(CASES))
def test_batched_engine_flies_the_scalar_cores_flight(case):
    spec = spec_of(case)
    res, traces = engine.fly([spec], traced=[0])
    fig, rows = fly_scalar(spec)
    got = traces[0]
    assert got.shape == rows.shape, (got.shape, rows.shape)
    assert float(np.max(np.abs(got - rows))) <= TOL
    r = res[0]
    assert (r["crashed"], r["crash_reason"], r["controller_steps"], r["mocap_dropped"]) == \
        (fig["crashed"], fig["crash_reason"], fig["controller_steps"], fig["mocap_dropped"])
    if fig["rms_m"] is not None:       # the engine sums in time order, numpy pairwise: rounding only
        assert r["rms_m"] == pytest.approx(fig["rms_m"], rel=1e-12)
        assert r["max_m"] == fig["max_m"]


def test_the_cases_cover_every_controller_reference_kind_and_outcome():
    """The crash cases crash (and the others do not), every law and every reference kind is flown."""
    laws, kinds, reasons = set(), set(), set()
    for case in CASES:
        spec = spec_of(case)
        laws.add(pack_controller(spec.controller)[0])
        kinds.add(type(spec.scenario.source).__name__ + (":climb" if getattr(spec.scenario.source, "climb_per_rad", 0)
                                                         else ""))
    for case in ("paper-ground-crash", "tracking-error-crash", "sosm_tracking-step"):
        reasons.add(engine.fly([spec_of(case)])[0][0]["crash_reason"])
    assert laws == {K.LAW_PAPER, K.LAW_TRACKING, K.LAW_LEE, K.LAW_PID}
    assert kinds == {"Step", "Circle", "Circle:climb", "FigureEight", "PaperLoop"}
    assert reasons == {"", "ground contact", "position error"}


@pytest.mark.parametrize("ctrl,scen", [("sosm_tracking", "circle_1hz"), ("cascaded_pid", "paper_loop")])
def test_oracle_is_the_bench_harness(ctrl, scen):
    """batch_oracle.fly_scalar with the bench's own mixer and no thrust error is control_bench.run:
    the same rows (t, truth, reference, attitude error, q), bit for bit."""
    sc = scenario(scen)
    w = world(13)
    kind = "loop" if scen == "paper_loop" else "track"
    center = sc.source.start_enu_m if kind == "loop" else None
    bench_sc = cb.Scenario(sc.name, kind, sc.duration_s, target_function(sc.source), sc.score_from_s, center,
                           loop_window=(0.5, 0.9) if kind == "loop" else None)
    b = dataclasses.replace(BENCH, settle_s=sc.settle_s)
    ref = cb.run(CONTROLLERS[ctrl], bench_sc, w, b, 13)["_trace"]
    _, rows = fly_scalar(FlightSpec(CONTROLLERS[ctrl], w, sc, nominal_mixer(w)))
    assert rows.shape[0] == ref.shape[0]
    assert np.array_equal(rows[:, [K.X_T, *range(K.X_POS, K.X_POS + 3), *range(K.X_REF, K.X_REF + 3),
                                   *range(K.X_Q, K.X_Q + 4)]], ref[:, [0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 11]])


def test_kernel_random_is_cpythons_random():
    """random()/gauss() interleaved as the mocap model draws them, across several regenerations of
    the Mersenne Twister state (624 words): the same doubles, bit for bit."""
    mt = np.array(random.Random(987654321).getstate()[1], dtype=np.int64)
    gnext = np.zeros(2)
    py = random.Random(987654321)
    for k in range(3000):
        if k % 3 == 0:
            assert K.mt_random(mt) == py.random()
        else:
            assert K.mt_gauss(mt, gnext, 0.0, 0.02) == py.gauss(0, 0.02)


def test_kernel_sum_and_norm_are_cpythons():
    """CPython 3.12's sum() (compensated) and math.hypot/math.dist (its own correctly rounded norm)
    differ from the plain formulas in the last bit often enough to matter to a sign function."""
    rng = np.random.default_rng(7)
    plain_differs = 0
    for _ in range(20000):
        a, b, c, d = (float(v) for v in rng.normal(size=4) * 10.0 ** rng.integers(-8, 3, size=4))
        assert K.py_sum3(a, b, c) == sum((a, b, c))
        assert K.py_sum4(a, b, c, d) == sum((a, b, c, d))
        assert K.py_norm(a, b, 0.0) == math.hypot(a, b)
        assert K.py_norm(a, b, c) == math.dist((a, b, c), (0.0, 0.0, 0.0))
        plain_differs += (0.0 + a + b + c) != sum((a, b, c))
    assert plain_differs > 0        # the test can tell the two apart


def test_a_batch_flown_in_chunks_gives_each_vehicle_the_same_result():
    specs = [spec_of(c) for c in ("tracking-gust", "pid-inertia", "paper-dropouts", "lee-latency-rate")]
    batch = engine.pack(specs)
    whole, _ = engine.fly_batch(batch)
    parts = np.vstack([engine.fly_batch(batch.take(idx))[0] for idx in ([2, 0], [3], [1])])
    assert np.array_equal(whole[[2, 0, 3, 1]], parts, equal_nan=True)


def test_a_parameter_the_kernel_does_not_know_stops_the_engine():
    """A scalar core that gains a parameter (say, a predictor's delay) must not be flown without it."""
    @dataclasses.dataclass(frozen=True)
    class WithPredictor(TrackingParams):
        predictor_delay_s: float = 0.0

    tr = CONTROLLERS["sosm_tracking"]
    p = WithPredictor(**{f.name: getattr(tr.params, f.name) for f in dataclasses.fields(TrackingParams)})
    with pytest.raises(ConfigError, match="predictor_delay_s"):
        pack_controller(TrackingSosm(tr.gains, p))


@pytest.mark.parametrize("ctrl", ["sosm_tracking", "lee_se3"])
def test_a_branch_the_kernel_does_not_implement_stops_the_engine_with_its_field_and_value(ctrl):
    with pytest.raises(ConfigError, match="angular_feedforward = False only, is True"):
        pack_controller(with_params(CONTROLLERS[ctrl], angular_feedforward=True))


def test_the_delay_compensation_and_a_radio_stop_the_engine():
    comp = cb.controllers(CONFIG / "control_bench.yaml", CONFIG / "controller_tracking_75hz.yaml",
                          CONFIG / "controller_flight_75hz.yaml", CONFIG / "controller_tracking_75hz_radio.yaml",
                          cb.world_link(BENCH, "realistic").latency_s)
    with pytest.raises(ConfigError, match="predictor.Compensated.*sosm_tracking_pred"):
        pack_controller(comp["sosm_tracking_pred"])
    tr = CONTROLLERS["sosm_tracking"]
    on = dataclasses.replace(tr.params, predictor=dataclasses.replace(tr.params.predictor, enabled=True))
    with pytest.raises(ConfigError, match="predictor.enabled = False only, is True"):
        pack_controller(TrackingSosm(tr.gains, on))
    link = cb.world_link(BENCH, "realistic")
    with pytest.raises(ConfigError, match="no radio.*link"):
        engine.pack([dataclasses.replace(spec_of("sosm_tracking-step"), link=link)])
    engine.pack([dataclasses.replace(spec_of("sosm_tracking-step"), link=cb.world_link(BENCH, "ideal_10ms"))])
    no_twist = dataclasses.replace(spec_of("sosm_tracking-step"), world=world(mocap={"stream_velocity": False}))
    with pytest.raises(ConfigError, match="stream_velocity"):
        engine.pack([no_twist])


def test_the_numpy_alternative_is_the_scalar_plant():
    """The vectorised plant that `quadfly bench sim` measures against the kernel flies the scalar
    RigidBodyPlant + MotorSet (take-off from the ground, then free flight), to rounding."""
    from quad_batch.numpy_plant import NumpyPlants
    from quad_sim_node.motors import MotorSet
    from quad_sim_node.rigid_body import RigidBodyPlant
    rng = np.random.default_rng(3)
    w = [world(vehicle={"mass_kg": m}) for m in (0.35, 0.422, 0.5)]
    sims = [(RigidBodyPlant(x.vehicle, x.plant_dt_s), MotorSet(x.motors)) for x in w]
    k = 1.0 - math.exp(-WORLD.plant_dt_s / WORLD.motors.time_constant_s)
    npp = NumpyPlants([x.vehicle.mass_kg for x in w], [x.vehicle.inertia for x in w],
                      [x.motors.allocation() for x in w], [k] * 3, WORLD.vehicle.gravity_mps2, WORLD.plant_dt_s)
    for step in range(600):
        cmd = 1.4 + 0.3 * rng.normal(size=(4, 3)) if step > 50 else np.zeros((4, 3))
        for i, (plant, motors) in enumerate(sims):
            motors.set_commands(list(cmd[:, i]))
            motors.step(plant.dt_s)
            thrust, torque = motors.wrench()
            plant.step(thrust, torque)
        npp.step(cmd)
    truth = np.array([[*p.state.pos_w, *p.state.vel_w, *p.state.q_wb, *p.state.omega_b] for p, _ in sims])
    assert truth[:, 2].min() > 0.05                       # all three took off
    assert np.max(np.abs(npp.x.T - truth)) < 1e-12
