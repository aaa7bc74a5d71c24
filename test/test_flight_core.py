"""Controller-side cores: mocap input, supervisor, setpoints, the flight core in closed loop."""
import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helpers import ctrl_params, mission_params, sim_params
from quad_bringup.flight_offline import OfflineFlight
from quad_sosm_control import quaternion as qt
from quad_sosm_control.mocap_input import MocapInput, PoseIn, TwistIn
from quad_sosm_control.safety import Check
from quad_sosm_control.setpoints import Circle, Ramp, Sampled
from quad_sosm_control.supervisor import Failsafe, FlightState, Supervisor

LEVEL = (1.0, 0.0, 0.0, 0.0)


def inp(**over):
    over.setdefault("velocity_source", "twist")
    return MocapInput(dataclasses.replace(ctrl_params().input, **over))


def feed(m, msg, rx_s=None):
    """Deliver a pose or twist received at its stamp (or at ``rx_s``) with the local clock reading that."""
    rx = msg.stamp_s if rx_s is None else rx_s
    rx = rx if math.isfinite(rx) else 0.0
    return (m.on_pose if isinstance(msg, PoseIn) else m.on_twist)(msg, rx, rx)


# --- mocap input --------------------------------------------------------------------------------
def test_pose_and_twist_pair_by_stamp_in_either_order():
    m = inp()
    assert feed(m, PoseIn(1.0, "world", (0, 0, 1), LEVEL)) is None
    st = feed(m, TwistIn(1.0005, "world", (0.1, 0, 0), (0, 0, 0.2)))
    assert st is not None and st.vel_enu == (0.1, 0, 0) and st.omega_flu == pytest.approx((0, 0, 0.2))
    assert feed(m, TwistIn(1.02, "world", (0.2, 0, 0), (0, 0, 0))) is None
    st = feed(m, PoseIn(1.02, "world", (0, 0, 1), LEVEL))
    assert st.vel_enu == (0.2, 0, 0) and st.dt_s == pytest.approx(0.02)


def test_world_frame_angular_velocity_is_turned_into_the_body():
    m = inp(twist_angular_frame="world")
    yaw90 = qt.from_axis_angle((0, 0, 1), math.pi / 2)
    feed(m, PoseIn(1.0, "world", (0, 0, 1), yaw90))
    st = feed(m, TwistIn(1.0, "world", (0, 0, 0), (0.0, 1.0, 0.0)))
    assert st.omega_flu == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("pose,reason", [
    (PoseIn(2.0, "world", (math.nan, 0, 1), LEVEL), "non_finite"),
    (PoseIn(2.0, "world", (0, 0, 1), (1.0, 0.5, 0.0, 0.0)), "bad_quaternion"),
    (PoseIn(0.5, "world", (0, 0, 1), LEVEL), "stale_stamp"),
    (PoseIn(1.0, "world", (0, 0, 1), LEVEL), "repeated_stamp"),
    (PoseIn(2.0, "map", (0, 0, 1), LEVEL), "wrong_frame"),
    (PoseIn(math.inf, "world", (0, 0, 1), LEVEL), "non_finite"),
])
def test_bad_poses_are_rejected_and_counted(pose, reason):
    m = inp(velocity_source="pose_difference")
    assert feed(m, PoseIn(1.0, "world", (0, 0, 1), LEVEL)) is not None
    assert feed(m, pose) is None
    assert m.counters.rejected[reason] == 1 and m.counters.rejected_total == 1
    assert feed(m, PoseIn(3.0, "world", (0, 0, 1), LEVEL)) is not None   # good input resumes


def test_quaternion_sign_is_made_continuous():
    m = inp(velocity_source="pose_difference")
    q = qt.from_axis_angle((1, 0, 0), 0.3)
    a = feed(m, PoseIn(1.0, "world", (0, 0, 1), q))
    b = feed(m, PoseIn(1.01, "world", (0, 0, 1), tuple(-c for c in q)))
    assert b.q_enu_flu == pytest.approx(a.q_enu_flu)


def test_pose_difference_velocity_against_a_known_motion():
    """Constant velocity and constant body rate: differences are exact, the filter converges to them."""
    m = inp(velocity_source="pose_difference", velocity_filter_tau_s=0.02)
    v, w = np.array([0.3, -0.1, 0.2]), np.array([0.5, -0.2, 1.0])
    r0 = Rotation.from_rotvec([0.1, 0.2, 0.3])
    st = None
    for k in range(200):
        t = k / 75
        q = (r0 * Rotation.from_rotvec(w * t)).as_quat(scalar_first=True)
        st = feed(m, PoseIn(t, "world", tuple(v * t), tuple(q)))
    assert st.vel_enu == pytest.approx(tuple(v), abs=1e-9)
    assert st.omega_flu == pytest.approx(tuple(w), abs=1e-9)


# --- supervisor --------------------------------------------------------------------------------
def sup():
    return Supervisor(ctrl_params().supervisor)


def test_arming_and_take_off_follow_the_states_and_name_every_failing_interlock():
    """The interlock rows themselves are tested in test_safety.py; here the supervisor's use of them."""
    s = sup()
    bad = [Check("mocap_fresh", False, "no motion capture for 0.42 s"), Check("upright", True, "tilt 1.0°"),
           Check("on_ground", False, "height 0.800 m above the ground (tolerance ±0.05 m)")]
    assert s.request_arm(0.0, bad) == (False, "mocap_fresh: no motion capture for 0.42 s; "
                                              "on_ground: height 0.800 m above the ground (tolerance ±0.05 m)")
    assert s.state is FlightState.DISARMED
    assert s.request_takeoff(0.0, []) == (False, "DISARMED: take-off needs ARMED")
    assert s.request_arm(0.0, [Check("upright", True, "tilt 1.0°")]) == (True, "armed")
    assert s.request_arm(0.0, []) == (False, "already ARMED")
    assert s.request_land(0.0)[0] is False
    assert s.request_takeoff(0.0, [Check("stage_armed", False, "wait")]) == (False, "stage_armed: wait")
    assert s.request_takeoff(0.0, [])[0] and s.state is FlightState.TAKING_OFF
    assert s.request_disarm(0.0) == (False, "TAKING_OFF: in the air, use land or emergency_stop")
    s.emergency_stop(1.0)
    assert s.state is FlightState.EMERGENCY
    assert s.request_arm(1.0, []) == (False, "in EMERGENCY: disarm first")
    assert s.request_disarm(1.0) == (True, "disarmed")


def test_watchdog_stages_follow_the_configured_limits():
    s = sup()
    p = s.params
    s.request_arm(0.0, [])
    s.request_takeoff(0.0, [])
    s.takeoff_complete(1.0)
    stages = {}
    for k in range(400):
        age = k * 0.01
        fs = s.watchdog(10.0 + age, age, 1.0)
        stages.setdefault(fs, age)
    assert stages[Failsafe.LEVEL_HOLD] == pytest.approx(p.level_after_s + 0.01, abs=1e-9)
    assert stages[Failsafe.DESCEND] == pytest.approx(p.descend_after_s + 0.01, abs=1e-9)
    assert stages[Failsafe.MOTORS_OFF] == pytest.approx(p.motors_off_after_s + 0.01, abs=1e-9)
    assert s.state is FlightState.DISARMED
    assert "failsafe motors off" in s.transitions[-1].reason


def test_watchdog_cuts_motors_at_once_when_the_last_height_was_on_the_ground():
    s = sup()
    s.request_arm(0.0, [])
    s.request_takeoff(0.0, [])
    assert s.watchdog(1.0, s.params.level_after_s + 0.01, 0.01) is Failsafe.MOTORS_OFF


def test_fresh_mocap_ends_the_failsafe():
    s = sup()
    s.request_arm(0.0, [])
    s.request_takeoff(0.0, [])
    s.watchdog(1.0, 0.3, 1.0)
    assert s.failsafe is Failsafe.LEVEL_HOLD
    s.watchdog(1.1, 0.01, 1.0)
    assert s.failsafe is Failsafe.NONE and s.state is FlightState.TAKING_OFF


# --- setpoints ---------------------------------------------------------------------------------
def fd(f, t, h=1e-5):
    return (np.array(f(t + h)) - np.array(f(t - h))) / (2 * h)


def test_circle_velocity_and_acceleration_match_finite_differences():
    c = Circle((0.0, 0.0, 1.0), 0.5, 3.0, 2.0)
    for t in (0.4, 1.7, 3.5, 5.0):
        sp = c.at(t)
        assert sp.vel_enu == pytest.approx(tuple(fd(lambda s: c.at(s).pos_enu, t)), abs=1e-6)
        assert sp.acc_enu == pytest.approx(tuple(fd(lambda s: c.at(s).vel_enu, t)), abs=1e-4)
    end = c.at(c.duration_s)
    assert end.done and end.pos_enu == pytest.approx((0.5, 0.0, 1.0), abs=1e-9)   # 2 full revolutions
    assert np.hypot(*c.at(2.0).pos_enu[:2]) == pytest.approx(0.5)


def test_sampled_trajectory_reproduces_a_cubic_exactly():
    """Hermite interpolation with exact velocities is exact for a cubic polynomial."""
    def p(t):
        return (t ** 3 - 2 * t, 0.5 * t ** 2, 1.0)

    def v(t):
        return (3 * t ** 2 - 2, t, 0.0)
    ts = [0.0, 0.7, 1.5, 2.0]
    tr = Sampled(ts, [p(t) for t in ts], [v(t) for t in ts])
    for t in (0.3, 1.0, 1.9):
        assert tr.at(t).pos_enu == pytest.approx(p(t), abs=1e-12)
        assert tr.at(t).vel_enu == pytest.approx(v(t), abs=1e-12)
    with pytest.raises(ValueError, match="increase"):
        Sampled([0.0, 0.0], [p(0), p(0)])


def test_ramp_reaches_its_end_at_constant_speed():
    r = Ramp((0, 0, 0), (0, 0, 1.0), 0.5)
    assert r.duration_s == pytest.approx(2.0)
    assert r.at(1.0).pos_enu == pytest.approx((0, 0, 0.5)) and r.at(3.0).done


# --- the flight core in closed loop (cores only, no DDS) --------------------------------------------
@pytest.fixture(scope="module")
def offline_mission():
    f = OfflineFlight(sim_params(), ctrl_params())
    m = f.fly_mission(mission_params())
    return f, m.summary()


def test_offline_mission_succeeds_with_stated_tolerances(offline_mission):
    """75 Hz, 10 ms mocap latency, 30 ms motor lag, sub-mm noise. Tolerances:
    hover RMS ≤ 3 cm (measured 1.4 cm: the take-off transient settling); each waypoint within
    5 cm at the end of its 6 s hold (the x-y poles are at ~-1.8 ± 1.7j 1/s: settled after ~3 s);
    circle RMS ≤ 30 cm (eq. 38 damps velocity instead of tracking it: a phase lag, measured 19 cm
    at 0.26 m/s); landing ends DISARMED."""
    f, s = offline_mission
    assert s["result"] == "success", s["reason"]
    ph = {p["name"]: p for p in s["phases"]}
    assert ph["hover"]["rms_m"] < 0.03
    for name in ("waypoint_1", "waypoint_2", "waypoint_3", "waypoint_4", "to_circle"):
        assert ph[name]["final_m"] < 0.05, (name, ph[name])
    assert ph["circle"]["rms_m"] < 0.30
    assert f.core.state is FlightState.DISARMED and f.sim.plant.on_ground
    assert max(abs(v) for cmd in f.log.torque_flu for v in cmd) <= 0.5


def test_offline_watchdog_brings_the_vehicle_down_with_motors_off():
    """Mocap lost in hover at t = 10 s: level-hold, descend, motors off at the configured ages, and
    the vehicle ends on the ground near where it was. Without attitude feedback the body keeps the rate
    the last commands and the motor lag leave it (measured ~0.04 rad/s): ~6° of tilt at touchdown 2 s
    later and ~0.5 m of drift; 1 m is the bound for "did not fly away"."""
    sp = sim_params(outage_start_s=10.0, outage_duration_s=100.0)
    f = OfflineFlight(sp, ctrl_params())
    f.run_until(0.5)
    assert f.core.arm(f.sim.t_s)[0] and f.core.takeoff(f.sim.t_s)[0]
    f.run_until(16.0)
    tr = [t for t in f.core.supervisor.transitions if "failsafe" in t.reason]
    p = f.core.params.supervisor
    last_rx = f.core.input.last.rx_s    # when the last sample before the outage was received
    assert 10.0 < last_rx < 10.03       # captured before 10 s, + 10 ms latency, + the driver's 10 ms poll
    got = {t.new.split("/")[1]: t.t_s for t in tr}
    for stage, limit in (("LEVEL_HOLD", p.level_after_s), ("DESCEND", p.descend_after_s),
                         ("MOTORS_OFF", p.motors_off_after_s)):
        # on receive time: late by at most one watchdog period (10 ms)
        assert 0.0 < got[stage] - last_rx - limit <= 0.01 + 1e-9, (stage, got)
    s = f.sim.state
    assert f.core.state is FlightState.DISARMED and f.sim.plant.on_ground
    assert f.sim.motors.thrust_n == pytest.approx([0.0] * 4, abs=1e-6)
    assert math.hypot(s.pos_w[0], s.pos_w[1]) < 1.0


def test_offline_mission_with_velocities_estimated_from_poses():
    """Many mocap servers send poses only: the same mission with velocity_source = pose_difference.
    Same tolerances as with the twist (the estimate lags by ~one filter constant, 20 ms)."""
    cp = ctrl_params()
    cp = dataclasses.replace(cp, input=dataclasses.replace(cp.input, velocity_source="pose_difference"))
    f = OfflineFlight(sim_params(), cp)
    s = f.fly_mission(mission_params()).summary()
    assert s["result"] == "success", s["reason"]
    ph = {p["name"]: p for p in s["phases"]}
    assert ph["hover"]["rms_m"] < 0.03 and ph["circle"]["rms_m"] < 0.30
    for name in ("waypoint_1", "waypoint_2", "waypoint_3", "waypoint_4"):
        assert ph[name]["final_m"] < 0.05, (name, ph[name])


def test_builtin_waypoints_start_when_take_off_completes():
    cp = ctrl_params()
    cp = dataclasses.replace(cp, trajectory=dataclasses.replace(cp.trajectory, type="waypoints"))
    f = OfflineFlight(sim_params(), cp)
    f.run_until(0.5)
    f.core.arm(f.sim.t_s)
    f.core.takeoff(f.sim.t_s)
    f.run_until(30.0)
    assert f.core.reference_name == "waypoints"
    wps = cp.trajectory.waypoints_enu_m
    # 4 waypoints x 4 s after a ~3.6 s take-off: at 30 s it holds the last one.
    assert f.sim.state.pos_w == pytest.approx(tuple(wps[-3:]), abs=0.05)


def test_a_short_mocap_stall_during_take_off_does_not_end_the_take_off_low():
    """0.3 s without mocap at 0.5 m on the way up (LEVEL_HOLD, then back): the take-off goes on to its
    height and only then is FLYING declared (regression: it used to hold at the stall height)."""
    f = OfflineFlight(sim_params(outage_start_s=2.0, outage_duration_s=0.3), ctrl_params())
    f.run_until(1.0)
    assert f.core.arm(f.sim.t_s)[0] and f.core.takeoff(f.sim.t_s)[0]
    f.run_until(12.0)
    reasons = [t.reason for t in f.core.supervisor.transitions]
    assert any("failsafe level and hold" in r for r in reasons) and "motion capture back" in reasons
    assert f.core.state is FlightState.FLYING
    assert f.sim.state.pos_w[2] == pytest.approx(1.0, abs=0.05)


def test_a_repeated_pose_waiting_for_its_twist_is_rejected_as_repeated():
    m = inp()
    assert feed(m, PoseIn(1.0, "world", (0, 0, 1), LEVEL)) is None        # waits for its twist
    assert feed(m, PoseIn(1.0, "world", (5, 5, 5), LEVEL)) is None        # same stamp again
    assert m.counters.rejected["repeated_stamp"] == 1 and m.counters.rejected["unpaired"] == 0
    st = feed(m, TwistIn(1.0, "world", (0, 0, 0), (0, 0, 0)))
    assert st.pos_enu == (0, 0, 1)                                           # the first one was kept


def test_armed_on_the_ground_disarms_when_mocap_is_older_than_descend_after_s():
    s = sup()
    p = s.params
    s.request_arm(0.0, [])
    assert s.watchdog(1.0, p.descend_after_s, 0.0) is Failsafe.NONE and s.state is FlightState.ARMED
    s.watchdog(1.0, p.descend_after_s + 0.01, 0.0)
    assert s.state is FlightState.DISARMED and "disarmed: no motion capture for 0.51 s" in s.transitions[-1].reason
