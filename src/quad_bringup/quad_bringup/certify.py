"""``quadfly gains certify``: a controller file flown N times on the batched engine (quad_batch) with
the vehicle, its motors and the motion capture drawn from the distributions of config/certify.yaml;
pass rates per scenario, a failure map over latency x mass, the worst trajectories; every flight
replayable alone from its seed (``--replay SEED``) and flyable through ``quadfly fly``.

A flight's seed decides everything about it: its scenario (the enabled ones in file order, seed
modulo their count), its inputs (numpy PCG64(seed), drawn in ``INPUTS`` order) and its motion-capture
noise (``random.Random(seed)``, the simulator's ``mocap.seed``). results.json is therefore the same
whatever the engine, the number of workers or the chunking, except its ``run`` block (engine,
workers, timing).
"""
from __future__ import annotations

import dataclasses
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import yaml

from quad_batch import campaign
from quad_batch import kernel as K
from quad_batch.engine import Batch, fly_batch, pack, result
from quad_batch.spec import FlightSpec, ScenarioSpec, nominal_mixer, queue_capacity
from quad_common.config import ConfigError, Validated, from_params, param, to_params
from quad_common.params_file import node_params, read_params_file
from quad_sim_node.motors import MotorParams
from quad_sim_node.simulator import SimNodeParams, SimParams
from quad_sosm_control.baselines import CascadedPid, LeeParams, LeeSe3, PaperSosm, PidParams
from quad_sosm_control.tracking import TrackingSosm
from quad_sosm_control.trajectories import Circle, FigureEight, Step

from . import config

SECTION = "quadfly_gains_certify"
Vec3 = tuple[float, float, float]
Range = tuple[float, float]


@dataclass(frozen=True)
class ScoredScenario(Validated):
    enabled: bool = param("fly this scenario")
    score_from_s: float = param("RMS and max of the position error from this time after the start", "s",
                                lo=0.0, hi=600.0)
    pass_rms_m: float = param("pass: RMS position error at most this", "m", lo=0.0, hi=10.0)
    pass_max_m: float = param("pass: largest position error at most this", "m", lo=0.0, hi=10.0)


@dataclass(frozen=True)
class HoverScenario(ScoredScenario):
    """Hold the start point."""


@dataclass(frozen=True)
class StepScenario(ScoredScenario):
    step_m: Vec3 = param("the step, world ENU, at t = 0", "m", lo=-10.0, hi=10.0)


@dataclass(frozen=True)
class CircleScenario(ScoredScenario):
    radius_m: float = param("circle radius (the circle starts at the start point)", "m", lo=0.01, hi=10.0)
    freq_hz: float = param("revolutions per second (ramped in over one period)", "Hz", lo=0.01, hi=5.0)
    climb_mps: float = param("climb rate (0: a circle, else a helix)", "m/s", lo=-2.0, hi=2.0)


@dataclass(frozen=True)
class EightScenario(ScoredScenario):
    radius_m: float = param("figure-eight half width", "m", lo=0.01, hi=10.0)
    freq_hz: float = param("figure-eights per second (ramped in over one period)", "Hz", lo=0.01, hi=5.0)


@dataclass(frozen=True)
class Scenarios(Validated):
    hover: HoverScenario
    step: StepScenario
    circle: CircleScenario
    figure_eight: EightScenario


@dataclass(frozen=True)
class Distributions(Validated):
    """Per flight, each input uniform on [lo, hi]."""

    mass_factor: Range = param("true mass over the vehicle file's (the controller keeps its own)", "",
                               lo=0.3, hi=3.0)
    inertia_factor: Range = param("true inertia tensor over the vehicle file's", "", lo=0.3, hi=3.0)
    com_offset_m: Range = param("centre of mass off the motors' centre in body x-y (direction uniform); the "
                                "mixer keeps the calibrated geometry", "m", lo=0.0, hi=0.1)
    motor_time_constant_s: Range = param("first-order lag of every motor", "s", lo=0.0, hi=0.5)
    thrust_map_error: Range = param("per motor: thrust made per thrust commanded, minus 1", "", lo=-0.5, hi=0.5)
    latency_s: Range = param("motion-capture latency", "s", lo=0.0, hi=1.0)
    jitter_s: Range = param("standard deviation of the extra latency (half-normal, capped at 3σ)", "s",
                            lo=0.0, hi=0.1)
    dropout_probability: Range = param("probability that a motion-capture sample is lost", "", lo=0.0, hi=0.9)
    noise_factor: Range = param("times every noise of the world's motion capture", "", lo=0.0, hi=20.0)
    rate_hz: Range = param("motion-capture rate, which is the controller's rate", "Hz", lo=1.0, hi=1000.0)

    def _validate(self) -> None:
        for f in dataclasses.fields(self):
            lo, hi = getattr(self, f.name)
            if lo > hi:
                self._fail(f.name, "must be [lo, hi] with lo <= hi")


@dataclass(frozen=True)
class CertifyParams(Validated):
    first_seed: int = param("seed of the first flight; flight i has first_seed + i", "", lo=0, hi=2 ** 31 - 1)
    settle_s: float = param("hover at the start point before the scenario", "s", lo=0.0, hi=60.0)
    flight_s: float = param("whole flight, settle included", "s", lo=0.5, hi=600.0)
    start_enu_m: Vec3 = param("start point (hovering), world ENU", "m", lo=-100.0, hi=100.0)
    hold_command_timeout_s: float = param("the vehicle holds the last command this long", "s", lo=0.001, hi=10.0)
    crash_error_m: float = param("a position error beyond this is a crash", "m", lo=0.01, hi=100.0)
    chunk_flights: int = param("flights per task", "", lo=1, hi=100000)
    worst_plotted: int = param("worst flights re-flown for worst.png", "", lo=0, hi=50)
    scenarios: Scenarios
    distributions: Distributions

    def _validate(self) -> None:
        if self.settle_s >= self.flight_s:
            self._fail("settle_s", f"must be below flight_s = {self.flight_s}")
        if not self.enabled:
            self._fail("scenarios", "enable at least one")

    @property
    def enabled(self) -> list[str]:
        return [f.name for f in dataclasses.fields(Scenarios) if getattr(self.scenarios, f.name).enabled]


def load_certify(path) -> CertifyParams:
    return from_params(CertifyParams, node_params(path, SECTION), source=f"{path} [{SECTION}]")


# ---- the controller under test --------------------------------------------------------------
LAWS = ("auto", "sosm", "lee_se3", "cascaded_pid")


def load_controller(path: Path, law: str = "auto"):
    """A control_api controller from a file: a sosm_controller file in its mode (paper or tracking),
    or the lee_se3 / cascaded_pid section of a file like config/control_bench.yaml."""
    sections = set(read_params_file(path))
    if law == "auto":
        found = [s for s in ("sosm_controller", "lee_se3", "cascaded_pid") if s in sections]
        if len(found) != 1:
            raise ConfigError(f"{path}: give --law (sections {sorted(sections)})")
        law = "sosm" if found[0] == "sosm_controller" else found[0]
    if law == "sosm":
        c = config.load_controller([path])
        return TrackingSosm(c.gains, c.tracking) if c.mode == "tracking" else PaperSosm(c.gains)
    cls, params = (LeeSe3, LeeParams) if law == "lee_se3" else (CascadedPid, PidParams)
    return cls(from_params(params, node_params(path, law), source=f"{path} [{law}]"))


# ---- one flight from its seed ---------------------------------------------------------------
INPUTS = ("mass_factor", "inertia_factor", "com_offset_m", "com_direction_rad", "motor_time_constant_s",
          "thrust_map_error", "latency_s", "jitter_s", "dropout_probability", "noise_factor", "rate_hz")


def draw_inputs(d: Distributions, seed: int) -> dict:
    """The flight's inputs, in INPUTS order from PCG64(seed)."""
    rng = np.random.Generator(np.random.PCG64(seed))

    def u(r):
        return float(rng.uniform(r[0], r[1]))
    return {"mass_factor": u(d.mass_factor), "inertia_factor": u(d.inertia_factor),
            "com_offset_m": u(d.com_offset_m), "com_direction_rad": u((0.0, 2.0 * math.pi)),
            "motor_time_constant_s": u(d.motor_time_constant_s),
            "thrust_map_error": [u(d.thrust_map_error) for _ in range(4)], "latency_s": u(d.latency_s),
            "jitter_s": u(d.jitter_s), "dropout_probability": u(d.dropout_probability),
            "noise_factor": u(d.noise_factor), "rate_hz": u(d.rate_hz)}


def scenario_spec(cp: CertifyParams, name: str) -> ScenarioSpec:
    s0 = tuple(cp.start_enu_m)
    sc = getattr(cp.scenarios, name)
    if name == "hover":
        src = Step(s0, (0.0, 0.0, 0.0))
    elif name == "step":
        src = Step(s0, sc.step_m)
    elif name == "circle":
        src = Circle((s0[0] - sc.radius_m, s0[1], s0[2]), sc.radius_m, sc.freq_hz, 1.0 / sc.freq_hz, sc.climb_mps)
    else:
        src = FigureEight(s0, sc.radius_m, sc.freq_hz, 1.0 / sc.freq_hz)
    return ScenarioSpec(name, src, cp.settle_s, cp.flight_s - cp.settle_s, sc.score_from_s, cp.crash_error_m)


def scenario_of(cp: CertifyParams, seed: int) -> str:
    names = cp.enabled
    return names[seed % len(names)]


def com_offset_flu(inputs: dict) -> tuple[float, float]:
    r, a = inputs["com_offset_m"], inputs["com_direction_rad"]
    return r * math.cos(a), r * math.sin(a)


def com_shifted(positions_flu_m: tuple[float, ...], inputs: dict) -> tuple[float, ...]:
    """Motor positions (x1, y1, ...) relative to the displaced centre of mass."""
    cx, cy = com_offset_flu(inputs)
    return tuple(p - (cx if k % 2 == 0 else cy) for k, p in enumerate(positions_flu_m))


def true_world(base: SimParams, cp: CertifyParams, inputs: dict, seed: int) -> SimParams:
    """The vehicle as it really is for this flight (the mixer and the controller keep the files')."""
    v, m, mc = base.vehicle, base.motors, base.mocap
    pos = com_shifted(m.positions_flu_m, inputs)
    nf = inputs["noise_factor"]
    return dataclasses.replace(
        base, command_timeout_s=cp.hold_command_timeout_s,
        vehicle=dataclasses.replace(v, mass_kg=v.mass_kg * inputs["mass_factor"],
                                    inertia_flu_kgm2=tuple(j * inputs["inertia_factor"] for j in v.inertia_flu_kgm2)),
        motors=dataclasses.replace(m, positions_flu_m=pos, time_constant_s=inputs["motor_time_constant_s"]),
        mocap=dataclasses.replace(mc, seed=int(seed), rate_hz=inputs["rate_hz"], latency_s=inputs["latency_s"],
                                  jitter_s=inputs["jitter_s"], dropout_probability=inputs["dropout_probability"],
                                  position_noise_m=mc.position_noise_m * nf, attitude_noise_rad=mc.attitude_noise_rad * nf,
                                  velocity_noise_mps=mc.velocity_noise_mps * nf,
                                  angular_velocity_noise_rps=mc.angular_velocity_noise_rps * nf))


def flight_spec(ctrl, base: SimParams, cp: CertifyParams, seed: int) -> tuple[FlightSpec, dict]:
    inputs = draw_inputs(cp.distributions, seed)
    spec = FlightSpec(ctrl, true_world(base, cp, inputs, seed), scenario_spec(cp, scenario_of(cp, seed)),
                      nominal_mixer(base), tuple(1.0 + e for e in inputs["thrust_map_error"]))
    return spec, inputs


def flight_batch(setup: "Setup", seeds: list[int]) -> tuple[Batch, list[dict]]:
    """The kernel's rows of these flights, and their inputs. The same rows as ``pack`` of
    ``flight_spec`` (test_certify pins them), made by changing the packed row of the flight's
    scenario in place: building and validating a SimParams per flight costs ~3 ms, 30 s for 10^4."""
    cp, world = setup.cp, setup.world
    base = {n: pack([FlightSpec(setup.ctrl, dataclasses.replace(world, command_timeout_s=cp.hold_command_timeout_s),
                                scenario_spec(cp, n), nominal_mixer(world))]) for n in cp.enabled}
    v, m, mc = world.vehicle, world.motors, world.mocap
    rows, inputs = [], []
    for seed in seeds:
        inp = draw_inputs(cp.distributions, seed)
        b = base[scenario_of(cp, seed)]
        W = b.W[0].copy()
        mass = v.mass_kg * inp["mass_factor"]
        j = np.array(tuple(x * inp["inertia_factor"] for x in v.inertia_flu_kgm2), dtype=float).reshape(3, 3)
        W[K.W_MASS], W[K.W_HOVER] = mass, mass * v.gravity_mps2
        W[K.W_J:K.W_J + 9] = j.ravel()
        W[K.W_JINV:K.W_JINV + 9] = np.linalg.inv(j).ravel()
        # MotorParams.allocation of the true geometry (the set is valid: only the centre moved)
        W[K.W_ALLOC:K.W_ALLOC + 16] = MotorParams.allocation(SimpleNamespace(
            positions_flu_m=com_shifted(m.positions_flu_m, inp), yaw_moment_coeff_m=m.yaw_moment_coeff_m,
            yaw_signs=m.yaw_signs)).ravel()
        tau = inp["motor_time_constant_s"]
        W[K.W_MOTOR_INSTANT] = 1.0 if tau == 0.0 else 0.0
        W[K.W_MOTOR_K] = 0.0 if tau == 0.0 else 1.0 - math.exp(-world.plant_dt_s / tau)
        W[K.W_THRUST_GAIN:K.W_THRUST_GAIN + 4] = tuple(1.0 + e for e in inp["thrust_map_error"])
        nf = inp["noise_factor"]
        W[K.W_MOCAP_PERIOD] = 1.0 / inp["rate_hz"]
        W[K.W_LATENCY], W[K.W_JITTER] = inp["latency_s"], inp["jitter_s"]
        W[K.W_NOISE:K.W_NOISE + 4] = (mc.position_noise_m * nf, mc.attitude_noise_rad * nf,
                                      mc.velocity_noise_mps * nf, mc.angular_velocity_noise_rps * nf)
        W[K.W_DROPOUT] = inp["dropout_probability"]
        W[K.W_QUEUE] = queue_capacity(inp["latency_s"], inp["jitter_s"], inp["rate_hz"], mc.driver_poll_hz)
        rows.append((b, W, seed))
        inputs.append(inp)
    batch = Batch(np.array([b.law[0] for b, _, _ in rows], dtype=np.int64).reshape(-1),
                  np.array([w for _, w, _ in rows]).reshape(-1, K.W_SIZE),
                  np.array([b.C[0] for b, _, _ in rows]).reshape(-1, K.C_SIZE),
                  np.array([b.R[0] for b, _, _ in rows]).reshape(-1, K.R_SIZE),
                  np.array([b.x0[0] for b, _, _ in rows]).reshape(-1, 13),
                  np.array([s for _, _, s in rows], dtype=np.int64))
    return batch, inputs


def entry(cp: CertifyParams, seed: int, inputs: dict, metrics_row: np.ndarray) -> dict:
    r = result(metrics_row)
    name = scenario_of(cp, seed)
    sc = getattr(cp.scenarios, name)
    passed = (not r["crashed"] and r["rms_m"] is not None and r["rms_m"] <= sc.pass_rms_m
              and r["max_m"] <= sc.pass_max_m)
    return {"seed": int(seed), "scenario": name, "inputs": inputs, "rms_m": r["rms_m"], "max_m": r["max_m"],
            "crashed": r["crashed"], "crash_reason": r["crash_reason"], "crash_time_s": r["crash_time_s"],
            "passed": passed}


# ---- the campaign ---------------------------------------------------------------------------
def _shown(path: Path) -> str:
    """A file as results name it: relative to the current directory when it is below it."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd()))
    except ValueError:
        return str(p)


@dataclass
class Setup:
    cp: CertifyParams
    ctrl: object
    base: SimNodeParams
    files: dict
    controller_file: Path

    @staticmethod
    def load(controller_file, sim_files=None, certify_file=None, law: str = "auto") -> "Setup":
        d = config.config_dir()
        sim_files = [Path(f) for f in (sim_files or [d / "paper_vehicle.yaml", d / "sim_flight.yaml"])]
        certify_file = Path(certify_file or d / "certify.yaml")
        controller_file = Path(controller_file)
        return Setup(load_certify(certify_file), load_controller(controller_file, law), config.load_sim_node(sim_files),
                     {"controller": _shown(controller_file), "law": law, "sim": [_shown(f) for f in sim_files],
                      "certify": _shown(certify_file)}, controller_file)

    @property
    def world(self) -> SimParams:
        return SimParams(**{f.name: getattr(self.base, f.name) for f in dataclasses.fields(SimParams)})

    def seeds(self, samples: int) -> list[int]:
        return [self.cp.first_seed + i for i in range(samples)]


def summarise(cp: CertifyParams, flights: list[dict]) -> dict:
    out = {}
    for name in cp.enabled:
        fs = [f for f in flights if f["scenario"] == name]
        rms = [f["rms_m"] for f in fs if f["rms_m"] is not None]
        mx = [f["max_m"] for f in fs if f["max_m"] is not None]
        n = len(fs)
        out[name] = {"flights": n, "passed": sum(f["passed"] for f in fs), "crashed": sum(f["crashed"] for f in fs),
                     "pass_rate": (sum(f["passed"] for f in fs) / n) if n else None,
                     "rms_m_median": float(np.median(rms)) if rms else None,
                     "rms_m_p95": float(np.percentile(rms, 95)) if rms else None,
                     "max_m_p95": float(np.percentile(mx, 95)) if mx else None,
                     "max_m_worst": float(max(mx)) if mx else None}
    n = len(flights)
    out["all"] = {"flights": n, "passed": sum(f["passed"] for f in flights),
                  "crashed": sum(f["crashed"] for f in flights),
                  "pass_rate": (sum(f["passed"] for f in flights) / n) if n else None}
    return out


def worst(flights: list[dict], k: int) -> list[dict]:
    """Crashed first (earliest crash first), then failed, then by the largest error."""
    def key(f):
        return (not f["crashed"], f["crash_time_s"] if f["crashed"] else 0.0, f["passed"],
                -(f["max_m"] if f["max_m"] is not None else math.inf))
    return sorted(flights, key=key)[:k]


def certify(setup: Setup, samples: int, out: Path, workers: int | None = None, scheduler: str | None = None,
            progress: bool = True) -> dict:
    cp = setup.cp
    wall0 = time.monotonic()
    seeds = setup.seeds(samples)
    batch, inputs = flight_batch(setup, seeds)
    pack_s = time.monotonic() - wall0
    engine = campaign.make_engine(workers, scheduler)
    bar = campaign.Progress(samples, "gains certify", progress)
    try:
        t_fly = time.monotonic()
        metrics, cpu_s = campaign.run(batch, engine, cp.chunk_flights, bar.update)
        fly_s = time.monotonic() - t_fly
    finally:
        engine.close()
    flights = [entry(cp, s, inp, m) for s, inp, m in zip(seeds, inputs, metrics)]
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(cp, flights)
    wall = time.monotonic() - wall0
    res = {"tool": "quadfly gains certify", "files": setup.files, "controller": type(setup.ctrl).__name__,
           "samples": samples, "first_seed": cp.first_seed,
           "scenarios": {n: {**to_params(getattr(cp.scenarios, n))} for n in cp.enabled},
           "certify": to_params(cp), "inputs_order": list(INPUTS), "summary": summary, "flights": flights,
           "run": {"engine": engine.name, "workers": engine.workers, "scheduler": scheduler, "wall_s": wall,
                   "pack_s": pack_s, "fly_s": fly_s, "workers_cpu_s": cpu_s,
                   "flights_per_s": samples / fly_s if fly_s > 0 else None,
                   "vehicle_steps_per_s": float(metrics[:, K.M_STEPS].sum()) / fly_s if fly_s > 0 else None}}
    (out / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    bad = worst(flights, cp.worst_plotted)
    traces = _traces(setup, [f["seed"] for f in bad])
    res["plots"] = plots(cp, flights, bad, traces, out)
    (out / "results.md").write_text(markdown(res, bad))
    return res


def _traces(setup: Setup, seeds: list[int]) -> dict[int, np.ndarray]:
    """The trajectories of some flights, re-flown here (the same flights: same seeds, same kernel)."""
    if not seeds:
        return {}
    _, tr = fly_batch(flight_batch(setup, seeds)[0], traced=range(len(seeds)))
    return {s: tr[i] for i, s in enumerate(seeds)}


def replay(setup: Setup, seed: int, out: Path) -> dict:
    """One flight alone: its entry (identical to the campaign's), trajectory.png, and the params files
    that `quadfly fly --sim DIR/sim.yaml --controller DIR/controller.yaml` flies."""
    spec, inputs = flight_spec(setup.ctrl, setup.world, setup.cp, seed)
    batch, _ = flight_batch(setup, [seed])
    metrics, tr = fly_batch(batch, traced=[0])
    e = entry(setup.cp, seed, inputs, metrics[0])
    d = out / f"replay-{seed}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "flight.json").write_text(json.dumps(e, indent=1) + "\n")
    write_sim_file(setup, spec, inputs, d / "sim.yaml")
    shutil.copyfile(setup.controller_file, d / "controller.yaml")
    trajectory_plot(e, tr[0], d / "trajectory.png")
    e["files"] = {"sim": str(d / "sim.yaml"), "controller": str(d / "controller.yaml")}
    e["fly"] = f"./quadfly fly --sim {d / 'sim.yaml'} --controller {d / 'controller.yaml'} --out {d / 'fly'}"
    return e


def hover_equivalent(spec: FlightSpec, inputs: dict) -> tuple[Vec3, Vec3]:
    """(force ENU [N], torque FLU [N·m]) that the centre-of-mass offset and the thrust-map error add at
    hover: the simulator node mixes with the vehicle's true geometry and exact motors, so `quadfly fly`
    gets them as constant disturbances. At hover thrust T: offset c -> τ = (-c_y T, c_x T, 0); gains
    1 + e_i on T/4 each -> (ΔT, Δτ) = A (T/4) e."""
    w = spec.world
    t = w.vehicle.mass_kg * w.vehicle.gravity_mps2
    cx, cy = com_offset_flu(inputs)
    dw = w.motors.allocation() @ (np.asarray(inputs["thrust_map_error"]) * t / 4.0)
    return (0.0, 0.0, float(dw[0])), (float(-cy * t + dw[1]), float(cx * t + dw[2]), float(dw[3]))


def write_sim_file(setup: Setup, spec: FlightSpec, inputs: dict, path: Path) -> None:
    """The flight's world as a quad_sim params file (the base sim files' other keys unchanged)."""
    w = spec.world
    motors = dataclasses.replace(w.motors, positions_flu_m=setup.base.motors.positions_flu_m)
    f, tq = hover_equivalent(spec, inputs)
    d = w.disturbances
    dist = dataclasses.replace(d, force_w_n=tuple(a + b for a, b in zip(d.force_w_n, f)),
                               torque_b_nm=tuple(a + b for a, b in zip(d.torque_b_nm, tq)))
    node = dataclasses.replace(setup.base, vehicle=w.vehicle, motors=motors, mocap=w.mocap, disturbances=dist)
    nested: dict = {}
    for key, value in to_params(node).items():
        *parents, leaf = key.split(".")
        cur = nested
        for p in parents:
            cur = cur.setdefault(p, {})
        cur[leaf] = value
    head = (f"# quadfly gains certify --replay {spec.world.mocap.seed}: the world of this flight for "
            "quad_sim / quadfly fly --sim.\n# Exact: mass, inertia, motor lag, mocap rate, latency, jitter, dropouts, "
            "noise and its seed.\n# The centre-of-mass offset and the thrust-map error are here as their hover "
            "equivalent\n# (disturbances.force_w_n / torque_b_nm): the node mixes with the true geometry.\n")
    path.write_text(head + yaml.safe_dump({config.SIM_NODE: {"ros__parameters": nested}}, sort_keys=False))


# ---- reports ---------------------------------------------------------------------------------
def markdown(res: dict, bad: list[dict]) -> str:
    s, r = res["summary"], res["run"]
    lines = [f"# quadfly gains certify: {res['files']['controller']} ({res['controller']})", "",
             f"{res['samples']} flights, seeds {res['first_seed']} .. {res['first_seed'] + res['samples'] - 1}; "
             f"world {' + '.join(res['files']['sim'])}; distributions {res['files']['certify']}.", "",
             f"**Pass rate {100 * (s['all']['pass_rate'] or 0):.1f} %** ({s['all']['passed']} of {s['all']['flights']}; "
             f"{s['all']['crashed']} crashed).", "",
             "| scenario | flights | passed | crashed | pass rate | RMS median [cm] | RMS p95 [cm] | max p95 [cm] | "
             "pass: RMS / max [cm] |", "|---|---|---|---|---|---|---|---|---|"]

    def cm(v):
        return "—" if v is None else f"{100 * v:.1f}"
    for name, d in s.items():
        if name == "all":
            continue
        sc = res["scenarios"][name]
        lines.append(f"| {name} | {d['flights']} | {d['passed']} | {d['crashed']} | "
                     f"{'—' if d['pass_rate'] is None else f'{100 * d['pass_rate']:.1f} %'} | {cm(d['rms_m_median'])} | "
                     f"{cm(d['rms_m_p95'])} | {cm(d['max_m_p95'])} | {cm(sc['pass_rms_m'])} / {cm(sc['pass_max_m'])} |")
    lines += ["", "Distributions (uniform on [lo, hi], per flight):", "", "| input | lo | hi |", "|---|---|---|"]
    for k, v in res["certify"].items():
        if k.startswith("distributions."):
            lines.append(f"| {k.split('.', 1)[1]} | {v[0]:g} | {v[1]:g} |")
    lines += ["", "Worst flights (re-flown in worst.png); replay one alone with "
              f"`quadfly gains certify --controller {res['files']['controller']} --replay SEED --out DIR`:", "",
              "| seed | scenario | crashed | RMS [cm] | max [cm] | mass × | latency [ms] | rate [Hz] | motor lag [ms] |",
              "|---|---|---|---|---|---|---|---|---|"]
    for f in bad:
        i = f["inputs"]
        lines.append(f"| {f['seed']} | {f['scenario']} | {f['crash_reason'] or 'no'} | {cm(f['rms_m'])} | "
                     f"{cm(f['max_m'])} | {i['mass_factor']:.3f} | {1e3 * i['latency_s']:.1f} | {i['rate_hz']:.0f} | "
                     f"{1e3 * i['motor_time_constant_s']:.0f} |")
    lines += ["", f"Run: {r['engine']} with {r['workers']} worker(s), {r['fly_s']:.1f} s flying "
              f"({r['flights_per_s'] or 0:.0f} flights/s, {r['vehicle_steps_per_s'] or 0:.3g} vehicle-steps/s; the "
              f"workers' CPU time {r['workers_cpu_s']:.1f} s), "
              f"{r['wall_s']:.1f} s in all. Plots: " + ", ".join(res["plots"]) + "."]
    return "\n".join(lines) + "\n"


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plots(cp: CertifyParams, flights: list[dict], bad: list[dict], traces: dict, out: Path) -> list[str]:
    plt = _plt()
    files = []
    names = cp.enabled
    fig, ax = plt.subplots(figsize=(7, 4))
    n = np.array([sum(f["scenario"] == s for f in flights) for s in names], dtype=float)
    ok = np.array([sum(f["passed"] for f in flights if f["scenario"] == s) for s in names])
    cr = np.array([sum(f["crashed"] for f in flights if f["scenario"] == s) for s in names])
    frac = np.divide(1.0, n, out=np.zeros_like(n), where=n > 0)
    ax.bar(names, 100 * ok * frac, color="tab:green", label="passed")
    ax.bar(names, 100 * (n - ok - cr) * frac, bottom=100 * ok * frac, color="tab:orange", label="failed (flew)")
    ax.bar(names, 100 * cr * frac, bottom=100 * (n - cr) * frac, color="tab:red", label="crashed")
    for k, s in enumerate(names):
        ax.text(k, 101, f"{100 * ok[k] * frac[k]:.1f} %", ha="center", fontsize=9)
    ax.set_ylim(0, 110)
    ax.set_ylabel("flights [%]")
    ax.set_title(f"Pass rate per scenario ({len(flights)} flights)")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "pass_rate.png", dpi=110)
    plt.close(fig)
    files.append("pass_rate.png")

    lat = np.array([1e3 * f["inputs"]["latency_s"] for f in flights])
    mass = np.array([f["inputs"]["mass_factor"] for f in flights])
    fail = np.array([not f["passed"] for f in flights])
    fig, ax = plt.subplots(figsize=(7, 5))
    if len(flights):
        bins = (np.linspace(lat.min(), lat.max() + 1e-9, 13), np.linspace(mass.min(), mass.max() + 1e-9, 11))
        tot, _, _ = np.histogram2d(lat, mass, bins)
        bad_h, _, _ = np.histogram2d(lat[fail], mass[fail], bins)
        rate = np.divide(bad_h, tot, out=np.full_like(tot, np.nan), where=tot > 0)
        m = ax.pcolormesh(bins[0], bins[1], 100 * rate.T, cmap="Reds", vmin=0, vmax=100, shading="flat")
        fig.colorbar(m, ax=ax, label="failed flights [%]")
        ax.scatter(lat[fail], mass[fail], s=6, c="k", marker="x", lw=0.6, label="a failed flight")
        if fail.any():
            ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("motion-capture latency [ms]")
    ax.set_ylabel("true mass / vehicle file's")
    ax.set_title("Failure map: latency x mass (all scenarios)")
    fig.tight_layout()
    fig.savefig(out / "failure_map.png", dpi=110)
    plt.close(fig)
    files.append("failure_map.png")

    if bad:
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5))
        for f in bad:
            a = traces.get(f["seed"])
            if a is None or not len(a):
                continue
            lab = f"seed {f['seed']} {f['scenario']}" + (f" ({f['crash_reason']})" if f["crashed"] else "")
            line, = a1.plot(a[:, K.X_POS], a[:, K.X_POS + 1], lw=1.0, label=lab)
            a1.plot(a[:, K.X_REF], a[:, K.X_REF + 1], "--", lw=0.7, color=line.get_color())
            a2.plot(a[:, K.X_T], np.linalg.norm(a[:, K.X_POS:K.X_POS + 3] - a[:, K.X_REF:K.X_REF + 3], axis=1),
                    lw=1.0, color=line.get_color(), label=lab)
        a1.set_aspect("equal", adjustable="datalim")
        a1.set_xlabel("x [m]")
        a1.set_ylabel("y [m]")
        a1.set_title("Worst flights: path (dashed: reference)")
        a2.set_xlabel("t from the scenario start [s]")
        a2.set_ylabel("position error [m]")
        a2.set_yscale("log")
        a2.set_title("Position error")
        for a in (a1, a2):
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "worst.png", dpi=110)
        plt.close(fig)
        files.append("worst.png")
    return files


def trajectory_plot(e: dict, a: np.ndarray, path: Path) -> None:
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.5))
    axs[0].plot(a[:, K.X_POS], a[:, K.X_POS + 1], label="flown")
    axs[0].plot(a[:, K.X_REF], a[:, K.X_REF + 1], "k--", lw=0.8, label="reference")
    axs[0].set_aspect("equal", adjustable="datalim")
    axs[0].set_xlabel("x [m]")
    axs[0].set_ylabel("y [m]")
    for i, c in enumerate("xyz"):
        axs[1].plot(a[:, K.X_T], a[:, K.X_POS + i] - a[:, K.X_REF + i], label=f"{c} error")
    axs[1].set_xlabel("t from the scenario start [s]")
    axs[1].set_ylabel("position error [m]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"seed {e['seed']}, {e['scenario']}: " + (f"crashed ({e['crash_reason']})" if e["crashed"] else
                 f"RMS {100 * e['rms_m']:.1f} cm, max {100 * e['max_m']:.1f} cm, {'passed' if e['passed'] else 'failed'}"))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main_print(res: dict) -> None:
    s = res["summary"]
    for name, d in s.items():
        pr = d["pass_rate"]
        print(f"  {name:<14} {d['passed']:6d}/{d['flights']:<6d} passed ({'—' if pr is None else f'{100 * pr:.1f} %'}), "
              f"{d['crashed']} crashed")
