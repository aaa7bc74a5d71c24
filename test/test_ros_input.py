"""The controller against the impersonated vrpn_mocap driver over DDS (real processes, lockstep): faster
servers than the driver's 100 Hz poll (bursts), the mocap PC's clock 3 s ahead or behind, and a server
without velocities (no twist topic at all). The 75 Hz default (driver stamps, twist) is the standard
mission of test_ros_flight. The short mission (test/missions/hil_short.yaml) keeps the wall time down;
its tolerances are the mission's own (settled within 0.2 m at each step, success)."""
import json
import subprocess
import sys

import pytest

from helpers import CONFIG, ROOT
from ros_helpers import new_domain_id, ros_env

pytestmark = pytest.mark.timeout(400)

CASES = {
    # rate, sim overlay (quad_sim: mocap.*), controller overlay (sosm_controller: input.*)
    "120hz_server_clock_ahead_3s": ("mocap:\n      rate_hz: 120.0\n      stamps: server\n      server_clock_offset_s: 3.0",
                                    "input:\n      estimate_stamp_offset: true", 3.0, True),
    "240hz_server_clock_behind_3s_no_twist": (
        "mocap:\n      rate_hz: 240.0\n      stamps: server\n      server_clock_offset_s: -3.0\n"
        "      stream_velocity: false", "input:\n      estimate_stamp_offset: true", -3.0, False),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_short_mission_against_the_driver_conventions(tmp_path, case):
    sim_extra, ctrl_extra, offset_s, twist = CASES[case]
    sim = tmp_path / "sim.yaml"
    sim.write_text(f"quad_sim:\n  ros__parameters:\n    {sim_extra}\n")
    ctrl = tmp_path / "ctrl.yaml"
    ctrl.write_text(f"sosm_controller:\n  ros__parameters:\n    {ctrl_extra}\n")
    out = tmp_path / "flight"
    domain = new_domain_id()
    p = subprocess.run([sys.executable, "-m", "quad_bringup.cli", "fly", "--out", str(out), "--quiet", "--no-record",
                        "--sim", str(CONFIG / "paper_vehicle.yaml"), "--sim", str(CONFIG / "sim_flight.yaml"),
                        "--sim", str(sim), "--controller", str(CONFIG / "controller_flight_75hz.yaml"),
                        "--controller", str(ctrl), "--mission", str(ROOT / "test" / "missions" / "hil_short.yaml"),
                        "--domain-id", str(domain)], env=ros_env(domain), capture_output=True, text=True, timeout=380)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["result"] == "success", s.get("reason")
    d = s["diagnostics"]["sosm_controller: flight"]
    poses, accepted = int(d["poses"]), int(d["accepted"])
    rejected = sum(int(v) for k, v in d.items() if k.startswith("rejected_"))
    waiting = int(d["waiting_poses_twists"].split("/")[0])
    assert poses == accepted + rejected + waiting, d          # every pose commanded or counted
    # a clean server: every pose commanded but those a newer one of the same burst superseded in the
    # queue, and those whose twist was (poses and twists are taken newest-first on their own topics)
    assert rejected == int(d["rejected_superseded"]) + int(d["rejected_unpaired"]) and accepted > 1000, d
    # the offset was estimated and removed (stamp - clock: the offset less the 10-20 ms latency + poll)
    assert abs(float(d["stamp_offset_s"]) - offset_s) < 0.05, d
    if not twist:
        assert d["velocity_source"] == "pose_difference" and int(d["twists"]) == 0, d
    else:
        # auto: the poses before the first twist arrived were taken with pose differences (1 on an idle
        # host; how many depends on when the sim's twist publisher, made at its first sample as vrpn_mocap
        # makes it, is discovered: a measurement). The twist that switched the source is unused (pairing
        # starts with the next pose), and every twist is paired, rejected for a reason, or waiting
        print(f"auto: {accepted - int(d['paired_twists'])} poses on pose differences before the first twist")
        tw_rejected = sum(int(v) for k, v in d.items() if k.startswith("twist_rejected_"))
        assert d["velocity_source"] == "twist" and int(d["twist_rejected_unused"]) >= 1, d
        assert int(d["twists"]) == int(d["paired_twists"]) + tw_rejected + int(d["waiting_poses_twists"].split("/")[1]), d
