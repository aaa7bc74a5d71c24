"""``quadfly bench control``: the SOSM (paper mode and tracking mode) against the controllers users
would pick instead (Lee's SE(3) controller, a PX4-style cascaded PID), each of the three tracking laws
with and without delay compensation (``quad_sosm_control.predictor``), on one harness and two worlds.

Worlds: ``realistic`` has the radio of a ground-station loop between the controller and the vehicle
(one-way latency ``link_latency_s`` ± ``link_jitter_s``, uniform, in order, ``link_loss`` of the
commands lost; a SiK/XBee link at 57 600 baud); ``ideal_10ms`` has none. Both: the paper's vehicle, motors with thrust-to-weight 3 and a 30 ms first-order lag, driven
through the suite's priority mixer (``quad_bridge.mixer``: yaw given up first, then roll/pitch, then
collective; what the bridge runs for a real vehicle) with the true geometry, motion capture at 75 Hz with 10 ms latency, 1 ms jitter and noise (0.5 mm,
2 mrad, 0.01 m/s, 0.02 rad/s per axis), plant RK4 at 1 kHz (config/sim_flight.yaml). Each controller
runs once per motion-capture sample, on that sample, with the measured interval; its command is held
by the vehicle from its arrival until the next one arrives. A compensated controller is told the
world's nominal delays (its predictor's ``link_latency_s`` is the world's mean) and sees the
reference at the instant its command takes effect (``lookahead_s``). Every run starts hovering at the
start point and settles ``settle_s`` first.

Scores (truth against the reference, at each sample's release):
  step     overshoot [%] and 2 % settling time of the stepped axis; RMS/max of the 3-D error
  circle   RMS / max error after the first (ramp-in) period; flown radius (mean distance from the
           centre in the horizontal plane over the same window)
  helix, figure-eight   RMS / max after the first period
  loop     max attitude error during the loops, altitude lost, loops completed, recovered
  all      crashed: ground contact, an error beyond crash_error_m, or a non-finite command
"""
from __future__ import annotations

import dataclasses
import json
import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quad_bridge.mixer import Mixer, MixerParams
from quad_common.config import ConfigError, Validated, from_params, param
from quad_common.params_file import node_params
from quad_sim_node.rigid_body import PlantState
from quad_sim_node.simulator import SimParams, Simulator
from quad_sosm_control import frames
from quad_sosm_control import quaternion as qt
from quad_sosm_control.baselines import CascadedPid, LeeParams, LeeSe3, PaperSosm, PidParams
from quad_sosm_control.control_api import AttitudeTarget, State, Target
from quad_sosm_control.flatness import FlatPoint
from quad_sosm_control.gains import SosmGains
from quad_sosm_control.predictor import Compensated, Predictor
from quad_sosm_control.references import PaperLoopParams, PaperLoopReference
from quad_sosm_control.tracking import TrackingParams, TrackingSosm
from quad_sosm_control.trajectories import Circle, FigureEight, Step

from . import config
from .radio import Link, Radio

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class BenchParams(Validated):
    seeds: tuple[float, ...] = param("motion-capture noise seeds", lo=0, hi=2147483647)
    settle_s: float = param("hover before each scenario", "s", lo=0.0, hi=3600.0)
    hold_command_timeout_s: float = param("the vehicle holds the last command this long", "s", lo=0.0, lo_open=True, hi=3600.0)
    start_enu_m: Vec3 = param("start point", "m", lo=-1000.0, hi=1000.0)
    step_m: Vec3 = param("step", "m", lo=-1000.0, hi=1000.0)
    step_duration_s: float = param("step scenario length", "s", lo=0.0, lo_open=True, hi=3600.0)
    circle_radius_m: float = param("circle radius", "m", lo=0.0, lo_open=True, hi=1000.0)
    circle_periods: float = param("periods flown (the first is the ramp-in)", "", lo=2.0, hi=1000.0)
    helix_freq_hz: float = param("helix frequency", "Hz", lo=0.0, lo_open=True, hi=10000.0)
    helix_climb_mps: float = param("helix climb rate", "m/s", lo=-340.0, hi=340.0)
    figure_eight_radius_m: float = param("figure-eight half width", "m", lo=0.0, lo_open=True, hi=1000.0)
    figure_eight_freq_hz: float = param("figure-eight frequency", "Hz", lo=0.0, lo_open=True, hi=10000.0)
    loop_start_height_m: float = param("loop scenario start height", "m", lo=1.0, hi=1000.0)
    loop_recover_height_m: float = param("loop scenario recovery height", "m", lo=0.5, hi=1000.0)
    loop_after_s: float = param("flown after the loops", "s", lo=0.0, hi=3600.0)
    robust_mass_factor: float = param("mass factor of the robustness case", "", lo=0.5, hi=3.0)
    robust_inertia_factor: float = param("inertia factor of the robustness case", "", lo=0.5, hi=3.0)
    robust_gust_n: Vec3 = param("gust force, world ENU", "N", lo=-1000.0, hi=1000.0)
    robust_gust_duration_s: float = param("gust length", "s", lo=0.0, hi=3600.0)
    robust_dropout_s: float = param("motion-capture outage length", "s", lo=0.0, hi=3600.0)
    robust_dropout_probability: float = param("random dropouts during the robustness cases", "", lo=0.0, hi=0.5)
    crash_error_m: float = param("error counted as a crash", "m", lo=0.0, lo_open=True, hi=1000.0)
    link_latency_s: float = param("realistic world: the radio's one-way latency (mean)", "s", lo=0.0, hi=0.3)
    link_jitter_s: float = param("realistic world: the latency varies uniformly by ± this", "s", lo=0.0, hi=0.1)
    link_loss: float = param("realistic world: probability that a command is lost on the radio", "", lo=0.0, hi=0.5)
    horizon_bounds_s: tuple[float, ...] = param("realistic world: the compensated tracking set flown with its prediction "
                                                "horizon cut to each of these, right and wrong model", "s",
                                                lo=0.0, hi=0.2)

    def _validate(self) -> None:
        if self.link_jitter_s > self.link_latency_s:
            self._fail("link_jitter_s", f"must not exceed link_latency_s = {self.link_latency_s}")


WORLDS = ("realistic", "ideal_10ms")


def world_link(b: BenchParams, world: str) -> Link:
    return Link(b.link_latency_s, b.link_jitter_s, b.link_loss) if world == "realistic" else Link()


@dataclass
class Scenario:
    name: str
    kind: str                          # step | track | loop
    duration_s: float
    target: object                     # t -> Target
    score_from_s: float = 0.0
    center: Vec3 | None = None
    sim: SimParams | None = None       # world override
    loop_window: tuple[float, float] | None = None
    loop_count: int = 0


def _pos_target(src):
    return lambda t: Target(src.at(t))


def load(bench_file: Path, config_dir: Path) -> tuple[BenchParams, SimParams]:
    """The benchmark's settings and its world (the simulator's section, without the node's keys)."""
    b = from_params(BenchParams, node_params(bench_file, "quadfly_bench_control"),
                    source=f"{bench_file} [quadfly_bench_control]")
    world = config.load_sim_node([config_dir / "paper_vehicle.yaml", config_dir / "sim_flight.yaml"])
    return b, SimParams(**{f.name: getattr(world, f.name) for f in dataclasses.fields(SimParams)})


def scenarios(b: BenchParams, world: SimParams) -> list[Scenario]:
    s0 = tuple(b.start_enu_m)
    r = b.circle_radius_m
    center = (s0[0] - r, s0[1], s0[2])          # the circle starts at the start point
    out = [Scenario("step_1m", "step", b.step_duration_s, _pos_target(Step(s0, b.step_m)))]
    for f in (0.3, 1.0):
        T = 1.0 / f
        out.append(Scenario(f"circle_{f:.1f}hz", "track", b.circle_periods * T,
                            _pos_target(Circle(center, r, f, T)), T, center))
    T = 1.0 / b.helix_freq_hz
    out.append(Scenario("helix", "track", b.circle_periods * T,
                        _pos_target(Circle(center, r, b.helix_freq_hz, T, b.helix_climb_mps)), T))
    T = 1.0 / b.figure_eight_freq_hz
    out.append(Scenario("figure_eight", "track", 3 * T,
                        _pos_target(FigureEight(s0, b.figure_eight_radius_m, b.figure_eight_freq_hz, T)), T))
    lp = PaperLoopParams(rise_height_m=b.loop_start_height_m, loop_start_s=1.0, loop_rate_hz=5.0, loop_count=4,
                         loop_axis="x", recover_height_m=b.loop_recover_height_m)
    loop_start = (s0[0], s0[1], b.loop_start_height_m)
    ref = PaperLoopReference(lp, frames.vec_i_from_enu((s0[0], s0[1], 0.0)))
    hover = world.vehicle.mass_kg * world.vehicle.gravity_mps2

    def loop_target(t):
        rr = ref.at(t)
        pos = frames.vec_enu_from_i(rr.pos_i)
        if rr.position_control:
            return Target(FlatPoint(pos), segment=rr.segment)
        return Target(FlatPoint(pos), AttitudeTarget(frames.q_enu_flu_from_q_ia(rr.q_id),
                                                     frames.vec_flu_from_a(rr.omega_d_a), hover), rr.segment)
    loop = Scenario("paper_loop", "loop", ref.loop_end_s + b.loop_after_s, loop_target, 0.0, loop_start,
                    loop_window=(lp.loop_start_s, ref.loop_end_s), loop_count=lp.loop_count)
    out.append(loop)
    # robustness: the 0.3 Hz circle in a changed world
    T = 1.0 / 0.3
    circ = _pos_target(Circle(center, r, 0.3, T))
    v = world.vehicle
    J = v.inertia_flu_kgm2
    cases = {
        "robust_mass": dataclasses.replace(world, vehicle=dataclasses.replace(v, mass_kg=v.mass_kg * b.robust_mass_factor)),
        "robust_inertia": dataclasses.replace(world, vehicle=dataclasses.replace(
            v, inertia_flu_kgm2=tuple(x * b.robust_inertia_factor for x in J))),
        "robust_model": dataclasses.replace(world, vehicle=dataclasses.replace(
            v, mass_kg=v.mass_kg * b.robust_mass_factor, inertia_flu_kgm2=tuple(x * b.robust_inertia_factor for x in J))),
        "robust_gust": dataclasses.replace(world, disturbances=dataclasses.replace(
            world.disturbances, gust_force_w_n=tuple(b.robust_gust_n), gust_start_s=b.settle_s + 1.5 * T,
            gust_duration_s=b.robust_gust_duration_s)),
        "robust_dropouts": dataclasses.replace(world, mocap=dataclasses.replace(
            world.mocap, outage_start_s=b.settle_s + 2.0 * T, outage_duration_s=b.robust_dropout_s,
            dropout_probability=b.robust_dropout_probability)),
    }
    for name, w in cases.items():
        out.append(Scenario(name, "track", b.circle_periods * T, circ, T, center, sim=w))
    return out


def _angle_between(q1, q2) -> float:
    return qt.angle(qt.mul(qt.conj(q1), q2))


def lookahead_s(controller, dt_s: float) -> float:
    """How far ahead of the sample a controller wants its reference (a compensated one: its horizon)."""
    f = getattr(controller, "lookahead_s", None)
    return f(dt_s) if f is not None else 0.0


def run(controller, sc: Scenario, world: SimParams, b: BenchParams, seed: int, link: Link = Link()) -> dict:
    w = sc.sim or world
    w = dataclasses.replace(w, mocap=dataclasses.replace(w.mocap, seed=int(seed)),
                            command_timeout_s=b.hold_command_timeout_s)
    first = sc.target(-1.0)               # before the scenario starts: where the vehicle hovers
    start = sc.center if sc.kind == "loop" else first.point.pos_enu
    sim = Simulator(w, PlantState.at_rest(tuple(start)))
    hover = w.vehicle.mass_kg * w.vehicle.gravity_mps2
    sim.motors.thrust_n = [hover / 4] * 4
    mp = w.motors
    mixer = Mixer(MixerParams("x", mp.positions_flu_m, mp.yaw_signs, mp.yaw_moment_coeff_m, mp.thrust_min_n,
                              mp.thrust_max_n))
    sim.set_motor_commands(list(mixer.mix(hover, (0.0, 0.0, 0.0)).thrust_n))
    controller.reset()
    record = getattr(controller, "record", None)
    radio = Radio(link, int(seed))
    world_omega = w.mocap.twist_angular_frame == "world"
    t0 = b.settle_s
    t_end = t0 + sc.duration_s
    last_stamp = None
    rows = []                    # t, truth xyz, ref xyz, att err, q_w..z truth
    step_s = []                  # wall time of each controller step (speed is reported, never asserted)
    crashed, why = False, ""
    dt_plant = w.plant_dt_s
    while sim.t_s < t_end - 1e-9 and not crashed:
        nxt = min(sim.next_event_s, sim.mocap.next_capture_s, radio.next_arrival_s, t_end)
        samples = sim.advance_to(max(sim.t_s + dt_plant, nxt))
        for u in radio.arrived(sim.t_s):
            sim.set_motor_commands(u)
        for smp in samples:
            t = smp.stamp_s - t0
            dt = 0.0 if last_stamp is None else smp.stamp_s - last_stamp
            last_stamp = smp.stamp_s
            ta = t + lookahead_s(controller, dt)
            tgt = sc.target(ta) if ta >= 0 else (
                Target(FlatPoint(tuple(start))) if sc.kind != "loop" else sc.target(0.0))
            omega = qt.rotate(qt.conj(smp.q_wb), smp.omega) if world_omega else smp.omega
            t_step = time.perf_counter()
            cmd = controller.step(State(smp.pos_w, smp.vel_w, smp.q_wb, omega), tgt, dt)
            step_s.append(time.perf_counter() - t_step)
            if not (math.isfinite(cmd.thrust_n) and all(math.isfinite(x) for x in cmd.torque_flu)):
                crashed, why = True, "non-finite command"
                break
            if record is not None:
                record(cmd.thrust_n, cmd.torque_flu)
            radio.send(sim.t_s, list(mixer.mix(cmd.thrust_n, cmd.torque_flu).thrust_n))
            for u in radio.arrived(sim.t_s):
                sim.set_motor_commands(u)
            st = sim.state
            tt = sim.t_s - t0
            ref_now = sc.target(tt) if tt >= 0 else sc.target(-1.0) if sc.kind != "loop" else sc.target(0.0)
            att = _angle_between(st.q_wb, ref_now.attitude.q_enu_flu) if ref_now.attitude is not None else math.nan
            rows.append((tt, *st.pos_w, *ref_now.point.pos_enu, att, *st.q_wb))
            err = math.dist(st.pos_w, ref_now.point.pos_enu)
            if st.pos_w[2] <= 0.01:
                crashed, why = True, "ground contact"
            elif sc.kind != "loop" and err > b.crash_error_m:      # the loop's recovery starts 4 m off
                crashed, why = True, f"error {err:.2f} m"
    a = np.array(rows)
    out = {"seed": int(seed), "crashed": crashed, "crash_reason": why, "_trace": a if len(a) else None,
           "step_us_p50": float(np.median(step_s) * 1e6) if step_s else math.nan}
    if crashed:
        out["crash_time_s"] = float(a[-1, 0]) if len(a) else 0.0
    if not len(a) or (crashed and sc.kind != "loop"):
        return out             # a crashed loop still says how far it got
    t, p, r = a[:, 0], a[:, 1:4], a[:, 4:7]
    m = t >= sc.score_from_s
    e = np.linalg.norm(p - r, axis=1)
    out["rms_m"] = float(np.sqrt(np.mean(e[m] ** 2)))
    out["max_m"] = float(e[m].max())
    if sc.kind == "step":
        axis = int(np.argmax(np.abs(b.step_m)))
        size = b.step_m[axis]
        x = (p[:, axis] - r[0, axis]) / size                # 0 -> 1
        post = t >= 0
        out["overshoot_pct"] = float(max(0.0, (x[post].max() - 1.0) * 100.0))
        outside = np.nonzero(post & (np.abs(x - 1.0) > 0.02))[0]
        out["settling_s"] = float(t[outside[-1]] if len(outside) else 0.0)
        if len(outside) and outside[-1] == len(t) - 1:
            out["settling_s"] = math.inf
    if sc.center is not None and sc.kind == "track":
        d = np.hypot(p[m, 0] - sc.center[0], p[m, 1] - sc.center[1])
        out["radius_m"] = float(d.mean())
    if sc.kind == "loop":
        lo, hi = sc.loop_window
        w_ = (t >= lo) & (t < hi)
        out["attitude_error_max_deg"] = float(np.degrees(np.nanmax(a[w_, 7]))) if w_.any() else math.nan
        out["altitude_lost_m"] = float(b.loop_start_height_m - p[t >= lo, 2].min())
        # loops completed: the body z axis' accumulated rotation about world x during the window
        q = a[w_, 8:12]
        zb = np.array([qt.rotate(tuple(qq), (0.0, 0.0, 1.0)) for qq in q])
        ang = np.unwrap(np.arctan2(zb[:, 1], zb[:, 2]))
        out["loops_completed"] = float(abs(ang[-1] - ang[0]) / (2 * math.pi)) if len(ang) else 0.0
        final_err = float(np.linalg.norm(p[-1] - r[-1]))
        out["final_error_m"] = final_err
        out["recovered"] = bool(final_err < 0.1 and not crashed)
        out.pop("rms_m")
        out.pop("max_m")
    return out


def _tracking(path: Path) -> TrackingSosm:
    tr = node_params(path, "sosm_controller")
    return TrackingSosm(from_params(SosmGains, tr, "gains.", strict=False, source=str(path)),
                        from_params(TrackingParams, tr, "tracking.", strict=False, source=str(path)))


def controllers(bench_file: Path, tracking_file: Path, paper_file: Path, compensated_file: Path,
                link_latency_s: float) -> dict:
    """The benchmark's controllers; the compensated ones share the predictor of ``compensated_file``
    (its tracking.predictor), told the world's link latency."""
    def section(node, cls):
        return from_params(cls, node_params(bench_file, node), source=f"{bench_file} [{node}]")
    lee_p, pid_p = section("lee_se3", LeeParams), section("cascaded_pid", PidParams)
    lee_pp, pid_pp = section("lee_se3_pred", LeeParams), section("cascaded_pid_pred", PidParams)
    comp = _tracking(compensated_file)
    pp = dataclasses.replace(comp.params.predictor, link_latency_s=link_latency_s)
    comp = TrackingSosm(comp.gains, dataclasses.replace(comp.params, predictor=pp))

    def predictor(mass_kg, gravity_mps2):
        return Predictor(pp, mass_kg, gravity_mps2)
    out = [_tracking(tracking_file),
           Compensated(comp, predictor(comp.gains.mass_kg, comp.gains.gravity_mps2)),
           PaperSosm(config.load_gains(paper_file)),
           LeeSe3(lee_p), Compensated(LeeSe3(lee_pp), predictor(lee_pp.mass_kg, lee_pp.gravity_mps2)),
           CascadedPid(pid_p), Compensated(CascadedPid(pid_pp), predictor(pid_pp.mass_kg, pid_pp.gravity_mps2))]
    return {c.name: c for c in out}


FIELDS = ("rms_m", "max_m", "overshoot_pct", "settling_s", "radius_m", "attitude_error_max_deg", "altitude_lost_m",
          "loops_completed", "final_error_m")


def summarise(runs: list[dict]) -> dict:
    """Per world, controller and scenario: median and worst (max, or min for loops_completed) over seeds."""
    return {wn: _summarise([r for r in runs if r["world"] == wn]) for wn in dict.fromkeys(r["world"] for r in runs)}


def _summarise(runs: list[dict]) -> dict:
    out: dict = {}
    for r in runs:
        out.setdefault(r["controller"], {}).setdefault(r["scenario"], []).append(r)
    summary = {}
    for c, scs in out.items():
        for s, rs in scs.items():
            d = {"crashed": sum(r["crashed"] for r in rs), "runs": len(rs)}
            for f in FIELDS:
                vals = [r[f] for r in rs if f in r]
                if vals:
                    d[f] = {"median": float(np.median(vals)),
                            "worst": float(min(vals) if f == "loops_completed" else max(vals))}
            if any("recovered" in r for r in rs):
                d["recovered"] = sum(bool(r.get("recovered")) for r in rs)
            summary.setdefault(c, {})[s] = d
    return summary


def markdown(summary: dict, meta: dict) -> str:
    lines = [f"Seeds {meta['seeds']}; median (worst) over seeds; ✗ = crashed in n of {len(meta['seeds'])} runs.", ""]
    for wn, sm in summary.items():
        lines += [f"### World `{wn}`: {meta['worlds'][wn]}", ""] + _table(sm) + [""]
    steps = meta.get("step_us_p50", {})
    if steps:
        lines += ["Controller step, median over all runs (wall time on the machine that ran it, "
                  f"{meta.get('machine', '')}) [µs]: " + ", ".join(f"{c} {v:.0f}" for c, v in steps.items()), ""]
    return "\n".join(lines)


def _table(summary: dict) -> list[str]:
    cs = list(summary)
    scen = list(next(iter(summary.values())))
    lines = []

    def cell(d, f, scale=1.0, fmt="{:.1f}"):
        if f not in d:
            return "✗ all" if d["crashed"] == d["runs"] else "—"
        v = d[f]
        txt = f"{fmt.format(v['median'] * scale)} ({fmt.format(v['worst'] * scale)})"
        return txt + (f" ✗{d['crashed']}" if d["crashed"] else "")
    lines += ["| scenario | figure | " + " | ".join(cs) + " |", "|---|---|" + "---|" * len(cs)]
    figs = {"step_1m": [("overshoot_pct", "overshoot [%]", 1, "{:.1f}"), ("settling_s", "2 % settling [s]", 1, "{:.2f}")],
            "paper_loop": [("attitude_error_max_deg", "attitude error max [deg]", 1, "{:.0f}"),
                           ("altitude_lost_m", "altitude lost [m]", 1, "{:.2f}"),
                           ("loops_completed", "loops completed", 1, "{:.2f}"),
                           ("final_error_m", "error at the end [m]", 1, "{:.3f}")]}
    for s in scen:
        rows = figs.get(s, [("rms_m", "RMS [cm]", 100, "{:.1f}"), ("max_m", "max [cm]", 100, "{:.1f}")])
        if s.startswith("circle") or s.startswith("robust"):
            rows = rows + [("radius_m", "flown radius [m]", 1, "{:.3f}")]
        for f, label, scale, fmt in rows:
            lines.append(f"| {s} | {label} | " + " | ".join(cell(summary[c][s], f, scale, fmt) for c in cs) + " |")
    return lines


def plots(traces: dict, out: Path, suffix: str = "") -> list[str]:
    """Figures of seed 1; ``suffix`` goes into the file names (one set per world)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    for scen, title in (("circle_1.0hz", "Circle r = 0.5 m at 1.0 Hz (seed 1, after ramp-in)"),
                        ("circle_0.3hz", "Circle r = 0.5 m at 0.3 Hz (seed 1)"), ("figure_eight", "Figure-eight (seed 1)")):
        fig, ax = plt.subplots(figsize=(6.5, 6))
        ref_drawn = False
        for c, a in traces.get(scen, {}).items():
            if a is None:
                continue
            if not ref_drawn:
                ax.plot(a[:, 4], a[:, 5], "k--", lw=0.8, label="reference")
                ref_drawn = True
            ax.plot(a[:, 1], a[:, 2], lw=1.0, label=c)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(title + suffix.replace("_", ", ", 1))
        fig.tight_layout()
        fig.savefig(out / f"{scen}{suffix}.png", dpi=110)
        plt.close(fig)
        files.append(f"{scen}{suffix}.png")
    for scen, col, label in (("step_1m", 1, "x [m]"), ("paper_loop", 3, "z [m]")):
        fig, ax = plt.subplots(figsize=(8, 4))
        for c, a in traces.get(scen, {}).items():
            if a is not None:
                ax.plot(a[:, 0], a[:, col], label=c)
        a0 = next((a for a in traces.get(scen, {}).values() if a is not None), None)
        if a0 is not None:
            ax.plot(a0[:, 0], a0[:, col + 3], "k--", lw=0.8, label="reference")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title({"step_1m": "Step of 1 m in x (seed 1)", "paper_loop": "The paper's loop: altitude (seed 1)"}[scen]
                     + suffix.replace("_", ", ", 1))
        fig.tight_layout()
        fig.savefig(out / f"{scen}{suffix}.png", dpi=110)
        plt.close(fig)
        files.append(f"{scen}{suffix}.png")
    return files


HORIZON_SCENARIOS = ("circle_0.3hz", "robust_model")


def horizon_effect(b: BenchParams, world: SimParams, scs: list[Scenario], compensated_file: Path, progress: bool) -> dict:
    """The compensated tracking set in the realistic world with its horizon bound at each of
    ``horizon_bounds_s``, with the disturbance observer off (the model error unseen) and on; on the
    0.3 Hz circle with the right model and with the wrong one (mass +30 %, inertia ×1.5)."""
    base = _tracking(compensated_file)
    link = world_link(b, "realistic")
    by_name = {s.name: s for s in scs}
    rows = []
    for bound in b.horizon_bounds_s:
        for observer in (False, True):
            pp = dataclasses.replace(base.params.predictor, link_latency_s=link.latency_s, horizon_max_s=bound,
                                     disturbance_observer=observer)
            law = TrackingSosm(base.gains, dataclasses.replace(base.params, predictor=pp))
            c = Compensated(law, Predictor(pp, base.gains.mass_kg, base.gains.gravity_mps2))
            for name in HORIZON_SCENARIOS:
                rs = [run(c, by_name[name], world, b, int(seed), link) for seed in b.seeds]
                for r in rs:
                    r.pop("_trace", None)
                ok = [r["rms_m"] for r in rs if not r["crashed"]]
                rows.append({"horizon_max_s": bound, "observer": observer, "scenario": name,
                             "crashed": sum(r["crashed"] for r in rs), "rms_m_median": float(np.median(ok)) if ok else None,
                             "horizon_s": c.lookahead_s(1.0 / world.mocap.rate_hz)})
                if progress:
                    print(f"[bench control] horizon bound {bound * 1e3:3.0f} ms, observer {'on ' if observer else 'off'} "
                          f"{name:<14}: {rows[-1]['rms_m_median']}", file=sys.stderr, flush=True)
    return {"rows": rows, "file": compensated_file.name}


def horizon_markdown(h: dict) -> str:
    lines = [f"### The horizon bound (`{h['file']}`, realistic world): 0.3 Hz circle RMS [cm], median of the seeds", "",
             "| horizon bound [ms] | horizon flown [ms] | observer | right model | mass +30 %, inertia ×1.5 |",
             "|---|---|---|---|---|"]
    cells: dict = {}
    for r in h["rows"]:
        v = "✗" if r["rms_m_median"] is None else f"{r['rms_m_median'] * 100:.1f}"
        if r["crashed"] and r["rms_m_median"] is not None:
            v += f" ✗{r['crashed']}"
        cells.setdefault((r["horizon_max_s"], r["observer"], r["horizon_s"]), {})[r["scenario"]] = v
    for (bound, obs, hz), d in cells.items():
        lines.append(f"| {bound * 1e3:.0f} | {hz * 1e3:.1f} | {'on' if obs else 'off'} | {d.get('circle_0.3hz', '—')} | "
                     f"{d.get('robust_model', '—')} |")
    return "\n".join(lines) + "\n"


def world_text(b: BenchParams, world: SimParams, name: str) -> str:
    m, mp = world.mocap, world.motors
    k = world_link(b, name)
    radio = (f"radio {k.latency_s * 1e3:.0f} ± {k.jitter_s * 1e3:.0f} ms, {k.loss * 100:.0f} % loss" if k.latency_s
             else "no radio")
    return (f"motion capture {m.rate_hz:.0f} Hz / {m.latency_s * 1e3:.0f} ms, {radio}, motors "
            f"{mp.time_constant_s * 1e3:.0f} ms, thrust-to-weight "
            f"{4 * mp.thrust_max_n / (world.vehicle.mass_kg * world.vehicle.gravity_mps2):.1f}, "
            f"plant {1 / world.plant_dt_s:.0f} Hz")


def bench_control(out: Path, bench_file=None, tracking_file=None, paper_file=None, only=None, progress=True,
                  compensated_file=None, worlds=WORLDS, controller_names=None) -> dict:
    d = config.config_dir()
    bench_file = Path(bench_file or d / "control_bench.yaml")
    tracking_file = Path(tracking_file or d / "controller_tracking_75hz.yaml")
    paper_file = Path(paper_file or d / "controller_flight_75hz.yaml")
    compensated_file = Path(compensated_file or d / "controller_tracking_75hz_radio.yaml")
    b, world = load(bench_file, d)
    scs = scenarios(b, world)
    if only:
        names = [s.name for s in scs]
        scs = [s for s in scs if any(o in s.name for o in only)]
        if not scs:
            raise ConfigError(f"--only {' '.join(only)}: no scenario's name contains that; the scenarios are "
                              f"{', '.join(names)}")
    out.mkdir(parents=True, exist_ok=True)
    runs, traces = [], {}
    per_world = {wn: controllers(bench_file, tracking_file, paper_file, compensated_file,
                                 world_link(b, wn).latency_s) for wn in worlds}
    if controller_names:
        per_world = {wn: {n: c for n, c in cs.items() if n in controller_names} for wn, cs in per_world.items()}
    total = sum(len(cs) for cs in per_world.values()) * len(scs) * len(b.seeds)
    k, wall0 = 0, time.monotonic()
    for wn, ctrls in per_world.items():
        link = world_link(b, wn)
        for sc in scs:
            for name, c in ctrls.items():
                for seed in b.seeds:
                    k += 1
                    r = run(c, sc, world, b, int(seed), link)
                    tr = r.pop("_trace", None)
                    if int(seed) == int(b.seeds[0]):
                        traces.setdefault(wn, {}).setdefault(sc.name, {})[name] = tr
                    r.update(world=wn, controller=name, scenario=sc.name)
                    runs.append(r)
                    if progress:
                        fig = ("crashed: " + r["crash_reason"]) if r["crashed"] else \
                            ", ".join(f"{f} {r[f]:.3g}" for f in FIELDS if f in r)
                        print(f"[bench control] {k:3d}/{total} {time.monotonic() - wall0:6.1f} s  {wn:<10} "
                              f"{sc.name:<16} {name:<18} seed {int(seed)}: {fig}", file=sys.stderr, flush=True)
    summary = summarise(runs)
    horizon = None
    if "realistic" in worlds and all(n in {s.name for s in scs} for n in HORIZON_SCENARIOS) and not controller_names:
        horizon = horizon_effect(b, world, scs, compensated_file, progress)
    meta = {"seeds": [int(s) for s in b.seeds], "world": "config/paper_vehicle.yaml + config/sim_flight.yaml",
            "worlds": {wn: world_text(b, world, wn) for wn in worlds},
            "files": {"bench": bench_file.name, "tracking": tracking_file.name, "paper": paper_file.name,
                      "compensated": compensated_file.name},
            "command": "quadfly bench control --out " + str(out),
            "machine": f"{platform.machine()}, Python {platform.python_version()}",
            "step_us_p50": {c: float(np.median([r["step_us_p50"] for r in runs if r["controller"] == c]))
                            for c in dict.fromkeys(r["controller"] for r in runs)},
            "wall_s": time.monotonic() - wall0}
    res = {"meta": meta, "runs": runs, "summary": summary, "horizon_bound": horizon}
    (out / "results.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    (out / "results.md").write_text(markdown(summary, meta) + ("\n" + horizon_markdown(horizon) if horizon else ""))
    res["plots"] = [f for wn, tr in traces.items() for f in plots(tr, out, f"_{wn}")]
    return res
