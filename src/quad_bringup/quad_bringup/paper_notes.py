"""`quadfly paper notes`: the measurements quoted in docs/paper-notes.md, recomputed from the code.

Each study prints a markdown section, so the document can be refreshed by pasting the output.
"""
from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from quad_sim_node.rigid_body import PlantState
from quad_sim_node.vehicle import VehicleParams
from quad_sosm_control import frames
from quad_sosm_control.references import HoldReference, PaperLoopReference
from quad_sosm_control.sosm import Reference

from . import metrics
from .offline import run_closed_loop
from .paper import PaperSetup


class _UncheckedVehicle(VehicleParams):
    """The paper's vehicle exactly as printed, which VehicleParams rightly refuses."""

    def _validate(self) -> None:
        pass


def j33_as_printed(setup: PaperSetup) -> str:
    j = list(setup.sim.vehicle.inertia_flu_kgm2)
    j[8] = 4.068e-9
    veh = _UncheckedVehicle(setup.sim.vehicle.mass_kg, tuple(j), setup.sim.vehicle.gravity_mps2)
    eig = np.linalg.eigvalsh(np.array(j).reshape(3, 3))
    ref = HoldReference(frames.vec_i_from_enu(setup.scenarios.regulation.target_enu_m))
    tr = run_closed_loop(veh, setup.gains, ref.at, 0.5, setup.sim.plant_dt_s, 1000.0, PlantState.at_rest())
    w = np.linalg.norm(tr.omega_flu_rps, axis=1)
    bad = np.nonzero((w > 100.0) | ~np.isfinite(w))[0]
    t_div = f"{tr.t_s[bad[0]] * 1000:.0f} ms" if len(bad) else "not within 0.5 s"
    return (f"- J33 as printed (4.068e-9 kg·m²): principal moments {', '.join(f'{e:.4g}' for e in eig)} kg·m²; "
            f"the two smallest sum to {eig[0] + eig[1]:.4g} < {eig[2]:.4g}, which no rigid body can have "
            f"(triangle inequality). In closed loop (1 kHz, paper gains) |Ω| exceeds 100 rad/s after {t_div}.")


def rate_sweep(setup: PaperSetup, rates=(1000.0, 500.0, 333.3333333333333, 250.0, 200.0, 100.0, 75.0)) -> str:
    lines = ["| controller rate [Hz] | 1 − K_d T/J11 | result | final error [mm] | max tilt [deg] |",
             "|---|---|---|---|---|"]
    j11 = setup.sim.vehicle.inertia_flu_kgm2[0]
    ref = HoldReference(frames.vec_i_from_enu(setup.scenarios.regulation.target_enu_m))
    for r in rates:
        n = max(1, math.ceil((1.0 / r) / setup.sim.plant_dt_s - 1e-9))
        dt = 1.0 / (r * n)
        tr = run_closed_loop(setup.sim.vehicle, setup.gains, ref.at, 10.0, dt, r,
                             PlantState((0.0, 0.0, 0.5), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
        err = np.linalg.norm(tr.pos_enu_m[-1] - np.array(setup.scenarios.regulation.target_enu_m)) * 1000
        stable = bool(tr.t_s[-1] >= 9.99 and tr.tilt_deg.max() < 30.0 and err < 50)
        pole = 1.0 - setup.gains.kd_diag[0] / (r * j11)
        lines.append(f"| {r:.0f} | {pole:+.2f} | {'stable' if stable else 'diverges'} | "
                     f"{err:.2f} | {tr.tilt_deg.max():.1f} |")
    return "\n".join(lines)


def sigma_growth(setup: PaperSetup, gammas=(0.001, 0.01, 0.1), seconds=60.0) -> str:
    lines = ["| γ [rad/s²] | max |σ| after 60 s [s] | max position error after 10 s [mm] |", "|---|---|---|"]
    target = setup.scenarios.regulation.target_enu_m
    ref = HoldReference(frames.vec_i_from_enu(target))
    for gm in gammas:
        g = dataclasses.replace(setup.gains, gamma_diag=(gm, gm, gm))
        tr = run_closed_loop(setup.sim.vehicle, g, ref.at, seconds, setup.sim.plant_dt_s, 1000.0,
                             PlantState.at_rest())
        late = tr.t_s >= 10.0
        err = np.linalg.norm(tr.pos_enu_m[late] - np.array(target), axis=1).max() * 1000
        lines.append(f"| {gm:g} | {np.abs(tr.sigma_s[-1]).max():.2f} | {err:.1f} |")
    return "\n".join(lines)


def t0_and_omega_d_steps(setup: PaperSetup) -> str:
    sc = setup.scenarios.loop
    base = PaperLoopReference(sc, (0.0, 0.0, 0.0))

    def single_segment(t: float) -> Reference:
        return dataclasses.replace(base.at(t), segment=0)

    rows = ["| S_d restarted at | k of eq. 15 [1/s] | peak |τ| at the Ω_d steps [N·m] | loops | max attitude "
            "error in loops [deg] | recovered |", "|---|---|---|---|---|---|"]
    for label, reffn, ks in (("every segment switch", base.at, (50.0, 200.0, 1000.0)),
                             ("activation only", single_segment, (200.0,))):
        for k in ks:
            g = dataclasses.replace(setup.gains, k_sd=k)
            tr = run_closed_loop(setup.sim.vehicle, g, reffn, sc.duration_s, setup.sim.plant_dt_s, 1000.0,
                                 PlantState.at_rest())
            m = metrics.loop_metrics(tr, sc.loop_start_s, base.loop_end_s, sc.recover_height_m)
            near = (np.abs(tr.t_s - sc.loop_start_s) < 0.05) | (np.abs(tr.t_s - base.loop_end_s) < 0.05)
            rows.append(f"| {label} | {k:g} | {np.abs(tr.torque_a_nm[near]).max():.2f} | {m['loops_completed']} | "
                        f"{m['max_attitude_error_deg']:.1f} | {m['recovered']} |")
    return "\n".join(rows)


def eq16_cross_term(setup: PaperSetup) -> str:
    sc = setup.scenarios.loop
    ref = PaperLoopReference(sc, (0.0, 0.0, 0.0))
    tr = run_closed_loop(setup.sim.vehicle, setup.gains, ref.at, sc.duration_s, setup.sim.plant_dt_s, 1000.0,
                         PlantState.at_rest())
    cross = np.linalg.norm(np.cross(tr.q_ia[:, 1:], tr.q_id[:, 1:]), axis=1)
    return (f"- Largest |q × q_d| over the loop run (the term whose sign eq. 16 as printed flips): "
            f"{cross.max():.2e}, against a largest |q_e| of {np.linalg.norm(tr.q_e, axis=1).max():.3f}.")


def main(progress: bool = True) -> None:
    setup = PaperSetup.load()
    studies = [("The J33 erratum", j33_as_printed), ("Sampling rate the paper's gains need", rate_sweep),
               ("Growth of σ", sigma_growth), ("t0 of S_d and the Ω_d steps of the loop", t0_and_omega_d_steps),
               ("Eq. 16 cross term", eq16_cross_term)]
    for i, (title, fn) in enumerate(studies):
        if progress:
            print(f"[notes] {i + 1}/{len(studies)} {title} ...", file=sys.stderr)
        print(f"### {title}\n\n{fn(setup)}\n", flush=True)
