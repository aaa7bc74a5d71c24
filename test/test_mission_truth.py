"""The mission's success rule: every phase's criterion and no crash (cores only, no DDS).

Regression: `quadfly fly` once printed "mission: success" after the vehicle crashed at 4 s, every
waypoint `reached: false` (the mission is timed, so it ran to its end and the vehicle "landed").
"""
import dataclasses
import json
import math

import pytest

from helpers import ctrl_params, mission_params, sim_params
from quad_bringup.flight_offline import OfflineFlight
from quad_bringup.mission import Mission, tilt_deg
from quad_sim_node.disturbances import Disturbances
from quad_sosm_control.supervisor import FlightState

UPRIGHT = (1.0, 0.0, 0.0, 0.0)
ON_THE_GROUND = (0.0, 0.0, 0.0)


def drive(mission: Mission, pos=ON_THE_GROUND, q=UPRIGHT, dt=0.01, t_end=200.0) -> list:
    """The controller's side of the mission by hand: every request accepted, states as a controller
    reports them; the vehicle stays at ``pos`` (it never left the ground: motors cut at take-off)."""
    t, state, actions = 0.0, "DISARMED", []
    while not (mission.done or mission.failed) and t < t_end:
        for a in mission.step(t, state, pos, True, q_enu_flu=q):
            actions.append((t, a.kind))
            state = {"arm": "ARMED", "takeoff": "TAKING_OFF", "land": "LANDING", "disarm": "DISARMED",
                     "emergency_stop": "EMERGENCY"}.get(a.kind, state)
        if state == "TAKING_OFF" and t > 3.0:
            state = "FLYING"            # what a controller without crash detection reports
        if state == "LANDING" and actions[-1][0] < t - 2.0:
            state = "DISARMED"
        t = round(t + dt, 9)
    return actions


def test_a_mission_that_runs_to_its_end_with_nothing_reached_fails_naming_each_phase():
    p = mission_params()
    m = Mission(p)
    kinds = [k for _, k in drive(m)]
    assert m.done and kinds[0] == "arm" and kinds[-1] == "disarm"      # the old rule called this success
    s = m.summary()
    assert s["result"] == "failed" and s["crash"] is None
    failed = {f["phase"]: f for f in s["failed"]}
    # hand-derived: the vehicle sits at the origin, so each error is the distance of that reference
    assert failed["hover"]["criterion"] == "tracked"
    assert f"largest error {p.takeoff_height_m:.3f} m > {p.hover_tolerance_m:g} m" in failed["hover"]["detail"]
    for k, w in enumerate(p.waypoints, start=1):
        assert f"{math.dist(w, ON_THE_GROUND):.3f} m >=" in failed[f"waypoint_{k}"]["detail"]
    start = p.circle().at(0.0).pos_enu
    assert f"{math.dist(start, ON_THE_GROUND):.3f} m" in failed["to_circle"]["detail"]
    r = p.circle_radius_m
    c = p.circle_center_enu_m
    assert failed["circle"]["criterion"] == "tracked"     # largest distance to a circle point: centre + r
    assert f"{math.hypot(math.hypot(*c[:2]) + r, c[2]):.3f} m >" in failed["circle"]["detail"]
    assert "land" not in failed and "arm" not in failed and "takeoff" not in failed
    ph = {x["name"]: x for x in s["phases"]}
    assert not any(ph[f"waypoint_{k}"]["reached"] for k in range(1, len(p.waypoints) + 1))
    assert ph["arm"]["start_s"] == 0.0                    # the time base: s after the arm request
    json.dumps(s, allow_nan=False)                        # summary.json holds no inf/nan


def test_a_mission_stopped_early_lists_what_was_not_flown():
    m = Mission(mission_params())
    m.step(0.0, "DISARMED", ON_THE_GROUND, True)
    m.step(0.1, "ARMED", ON_THE_GROUND, True)
    m.failed = "interrupted"
    s = m.summary()
    assert s["result"] == "failed" and s["reason"] == "interrupted"
    assert s["failed"][0] == {"phase": "takeoff", "criterion": "completed", "detail": "interrupted"}
    assert s["failed"][-1]["criterion"] == "flown" and s["failed"][-1]["detail"].startswith("not flown: hover,")
    assert s["phases"][-1]["duration_s"] == 0.0           # ends at the last step, not at infinity


def test_tilt_of_the_body_z_axis():
    assert tilt_deg(UPRIGHT) == 0.0
    for deg, axis in ((30.0, (1, 0, 0)), (75.0, (0, 1, 0)), (180.0, (1, 0, 0)), (20.0, (0, 0, 1))):
        h = math.radians(deg) / 2
        q = (math.cos(h), *(math.sin(h) * a for a in axis))
        assert tilt_deg(q) == pytest.approx(0.0 if axis == (0, 0, 1) else deg, abs=1e-6)


def test_a_mission_whose_vehicle_flips_ends_at_the_crash_with_an_emergency_stop():
    """A torque disturbance of 0.3 N·m about x once the first waypoint is commanded (J_xx = 2.1e-3
    kg·m²: 140 rad/s², more than the 75 Hz loop rejects in time): the vehicle rolls past 60° within a
    fraction of a second. The mission must fail at the crash, name it, stop the motors through the
    controller's emergency_stop, and fly nothing after it."""
    f = OfflineFlight(sim_params(), ctrl_params())
    hit = {}

    def fault(flight, mission):
        if not hit and mission.phases and mission.phases[-1].name == "waypoint_1":
            hit["t"] = flight.sim.t_s
            flight.sim.disturbances = Disturbances(dataclasses.replace(flight.sim.params.disturbances,
                                                                       torque_b_nm=(0.3, 0.0, 0.0)))
    m = f.fly_mission(mission_params(), fault=fault)
    s = m.summary()
    assert hit and s["result"] == "failed"
    assert s["crash"]["phase"] == "waypoint_1" and s["crash"]["reason"].startswith("tilt ")
    t_hit = hit["t"] - s["t0_s"]
    assert t_hit < s["crash"]["t_s"] < t_hit + 1.0       # within a second of the disturbance (0.1 s seen)
    assert s["failed"][0]["criterion"] == "no crash"
    assert s["failed"][-1]["detail"].startswith("not flown: waypoint_2,")
    assert f.core.state is FlightState.EMERGENCY          # the mission's emergency_stop reached the core
    assert s["phases"][-1]["name"] == "waypoint_1" and not s["phases"][-1]["ok"]
