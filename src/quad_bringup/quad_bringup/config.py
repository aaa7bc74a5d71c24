"""Where the offline tools find the params files, and how they read them into the cores' types.

The files are the ones the nodes are started with (``--params-file``); the offline tools read the
node's own section, so there is one place where each number lives.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from quad_common.config import Validated, from_params, param
from quad_common.params_file import node_params
from quad_sim_node.simulator import SimNodeParams
from quad_sim_node.vehicle import PlantParams
from quad_sosm_control.flight_core import ControllerParams
from quad_sosm_control.gains import SosmGains
from quad_sosm_control.references import PaperLoopParams

Vec3 = tuple[float, float, float]

SIM_NODE = "quad_sim"
CONTROLLER_NODE = "sosm_controller"
PAPER_SECTION = "quadfly_paper"
MISSION_SECTION = "quadfly_mission"
BRIDGE_NODE = "quad_bridge"


def config_dir() -> Path:
    """``$QUAD_SOSM_CONFIG``, else the ``config/`` of the source tree this package runs from or of
    the current directory."""
    env = os.environ.get("QUAD_SOSM_CONFIG")
    if env:
        return Path(env)
    candidates = [Path.cwd() / "config"] + [p / "config" for p in Path(__file__).resolve().parents]
    for c in candidates:
        if (c / "paper_vehicle.yaml").is_file():
            return c
    raise FileNotFoundError("cannot find the config/ directory; set QUAD_SOSM_CONFIG=/path/to/config")


def load_plant(paths) -> PlantParams:
    """The vehicle and plant step out of the simulator's section (other sim keys are not read)."""
    return from_params(PlantParams, node_params(paths, SIM_NODE), strict=False, source=f"{paths} [{SIM_NODE}]")


def load_gains(path: str | Path) -> SosmGains:
    return from_params(SosmGains, node_params(path, CONTROLLER_NODE), "gains.",
                       source=f"{path} [{CONTROLLER_NODE}]")


@dataclass(frozen=True)
class RegulationParams(Validated):
    """Sec. III-B regulation scenario."""

    target_enu_m: Vec3 = param("regulation point in world ENU (z up)", "m", lo=-1000.0, hi=1000.0)
    duration_s: float = param("simulated time", "s", lo=0.0, lo_open=True, hi=3600.0)


@dataclass(frozen=True)
class LoopScenarioParams(PaperLoopParams):
    """Sec. III-C loop scenario: the manoeuvre and how long to simulate it."""

    duration_s: float = param("simulated time", "s", lo=0.0, lo_open=True, hi=3600.0)


@dataclass(frozen=True)
class PaperScenarios(Validated):
    control_rate_hz: float = param("controller rate (the plant runs at its own step)", "Hz",
                                   lo=0.0, lo_open=True, hi=10000.0)
    regulation: RegulationParams
    loop: LoopScenarioParams


def load_scenarios(path: str | Path) -> PaperScenarios:
    return from_params(PaperScenarios, node_params(path, PAPER_SECTION), source=f"{path} [{PAPER_SECTION}]")


def load_sim_node(paths) -> SimNodeParams:
    """The simulator node's whole section (strict: an unknown key is an error)."""
    return from_params(SimNodeParams, node_params(paths, SIM_NODE), source=f"{paths} [{SIM_NODE}]")


def load_controller(paths) -> ControllerParams:
    """The controller node's whole section (strict; ``use_sim_time`` is ROS's own)."""
    params = {k: v for k, v in node_params(paths, CONTROLLER_NODE).items() if k != "use_sim_time"}
    return from_params(ControllerParams, params, source=f"{paths} [{CONTROLLER_NODE}]")


def load_mission(paths):
    from .mission import MissionParams
    return from_params(MissionParams, node_params(paths, MISSION_SECTION), source=f"{paths} [{MISSION_SECTION}]")


def load_bridge(paths):
    from quad_bridge.bridge import BridgeParams
    return from_params(BridgeParams, node_params(paths, BRIDGE_NODE), source=f"{paths} [{BRIDGE_NODE}]")
