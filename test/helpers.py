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


def check_time_base(out: pathlib.Path) -> dict:
    """A `quadfly fly` output has one time base (s after the arm request, ``t0_s`` on the flight's
    clock) in summary.json and in every figure. Oracles read from the bag with mcap alone: the mission
    stamps each setpoint with the moment its phase began, so the k-th /command_pose is waypoint k's
    start; each figure's time axis (read back from its artists) spans the data of the bag on that base,
    and its vertical lines are the phase starts."""
    import json
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    s = json.loads((out / "summary.json").read_text())
    t0, ph = s["t0_s"], {p["name"]: p for p in s["phases"]}
    stamps: dict[str, list[float]] = {}
    for f in sorted(pathlib.Path(s["bag"]).glob("*.mcap")):
        with open(f, "rb") as fh:
            for _, ch, msg, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                    topics=["/command_pose", "/command_trajectory", "/command_wrench"]):
                ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec or msg.log_time   # unstamped: log
                stamps.setdefault(ch.topic, []).append(ns * 1e-9 - t0)                     # time, as the figures
    setpoints = [n for n in ph if n.startswith("waypoint_")] + ["to_circle"]
    assert len(stamps["/command_pose"]) == len(setpoints), stamps["/command_pose"]
    for name, t in zip(setpoints, stamps["/command_pose"]):
        assert t == _approx(ph[name]["start_s"], 1e-6), name
    assert stamps["/command_trajectory"][0] == _approx(ph["circle"]["start_s"], 1e-6)
    marks = [p["start_s"] for p in s["phases"]]
    for name, ax in s["figures"].items():
        assert ax["marks_s"] == _approx(sorted(marks), 1e-9), name
    cmd = stamps["/command_wrench"]
    assert s["figures"]["commands.png"]["t_min_s"] == _approx(min(cmd), 1e-6)
    assert s["figures"]["commands.png"]["t_max_s"] == _approx(max(cmd), 1e-6)
    return s


def _approx(x, tol):
    import pytest
    return pytest.approx(x, abs=tol)
