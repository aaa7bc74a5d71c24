"""The paper's two simulations (Sec. III-B regulation, Sec. III-C loop): run, measure, plot."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from quad_sim_node.rigid_body import PlantState
from quad_sim_node.vehicle import PlantParams
from quad_sosm_control import frames
from quad_sosm_control.gains import SosmGains
from quad_sosm_control.references import HoldReference, PaperLoopReference

from . import config, metrics, plots
from .offline import Trace, run_closed_loop


@dataclass(frozen=True)
class PaperSetup:
    sim: PlantParams
    gains: SosmGains
    scenarios: config.PaperScenarios

    @staticmethod
    def load(vehicle_file=None, gains_file=None, scenario_file=None) -> "PaperSetup":
        d = config.config_dir()
        return PaperSetup(config.load_plant(vehicle_file or d / "paper_vehicle.yaml"),
                          config.load_gains(gains_file or d / "paper_gains_1khz.yaml"),
                          config.load_scenarios(scenario_file or d / "paper_scenarios.yaml"))


def run_regulation(setup: PaperSetup, progress: bool = False) -> tuple[Trace, dict]:
    sc = setup.scenarios.regulation
    ref = HoldReference(frames.vec_i_from_enu(sc.target_enu_m))
    tr = run_closed_loop(setup.sim.vehicle, setup.gains, ref.at, sc.duration_s, setup.sim.plant_dt_s,
                         setup.scenarios.control_rate_hz, PlantState.at_rest(), "regulation", progress)
    m = metrics.regulation_metrics(tr, sc.target_enu_m)
    m["control_rate_hz"] = setup.scenarios.control_rate_hz
    return tr, m


def run_loop(setup: PaperSetup, progress: bool = False) -> tuple[Trace, dict, PaperLoopReference]:
    sc = setup.scenarios.loop
    ref = PaperLoopReference(sc, (0.0, 0.0, 0.0))
    tr = run_closed_loop(setup.sim.vehicle, setup.gains, ref.at, sc.duration_s, setup.sim.plant_dt_s,
                         setup.scenarios.control_rate_hz, PlantState.at_rest(), "loop", progress)
    m = metrics.loop_metrics(tr, sc.loop_start_s, ref.loop_end_s, sc.recover_height_m)
    m["control_rate_hz"] = setup.scenarios.control_rate_hz
    return tr, m, ref


def write_regulation(out: Path, setup: PaperSetup, progress: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    tr, m = run_regulation(setup, progress)
    plots.position(tr, out / "fig2_position.png", "Regulation to (0.1, 0.1, 0.5) m (paper Fig. 2)")
    plots.quaternion(tr, out / "fig3_quaternion.png", "Attitude quaternion (paper Fig. 3)")
    plots.torque_thrust(tr, out / "fig4_torque_thrust.png", "Torque and thrust (paper Fig. 4)")
    plots.sliding_surface(tr, out / "sliding_surface.png", "Sliding surface and σ during regulation")
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    return m


def write_loop(out: Path, setup: PaperSetup, progress: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    tr, m, ref = run_loop(setup, progress)
    zoom = (ref.params.loop_start_s - 0.1, ref.loop_end_s + 0.4)
    plots.position(tr, out / "fig5_height.png", "Height and x, y during the loop manoeuvre (paper Fig. 5)")
    plots.quaternion(tr, out / "fig6_quaternion.png", "Quaternion through the loops (paper Fig. 6)", zoom)
    plots.sliding_surface(tr, out / "fig7_sliding_surface.png", "Sliding surface S_q (paper Fig. 7)", zoom)
    plots.torque_thrust(tr, out / "torque_thrust.png", "Torque and thrust during the loop manoeuvre")
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    return m
