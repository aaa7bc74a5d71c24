"""Shared test helpers: the project's params files, loaded the way the tools load them."""
import dataclasses
import pathlib

from quad_bringup import config

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
SIM_FILES = [CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml"]
# The simulator is flown without a bridge: no vehicle link to require (config/controller_sim.yaml).
CTRL_FILES = [CONFIG / "controller_flight_75hz.yaml", CONFIG / "controller_sim.yaml"]


def sim_params(**mocap):
    p = config.load_sim_node(SIM_FILES)
    if mocap:
        p = dataclasses.replace(p, mocap=dataclasses.replace(p.mocap, **mocap))
    return p


def ctrl_params():
    return config.load_controller(CTRL_FILES)


def mission_params():
    return config.load_mission(CONFIG / "mission.yaml")
