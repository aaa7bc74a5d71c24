"""The safety layer, cores only: every interlock (refused and passed, at hand-derived thresholds), every
geofence stage, every crash detector, the take-off abort and touchdown, the vehicle link, and the
paper's loop flown on purpose.

Synthetic flights (``Synth``) feed the flight core hand-made motion-capture samples at 75 Hz, so each
threshold is crossed at a known sample; closed loops (``OfflineFlight``) fly the simulator.
"""
import dataclasses as dc
import json
import math

import numpy as np
import pytest

from helpers import CONFIG, CTRL_FILES, ctrl_params, sim_params
from quad_bringup import config
from quad_bringup.flight_offline import OfflineFlight
from quad_common.config import ConfigError
from quad_sim_node.disturbances import Disturbances
from quad_sosm_control import quaternion as qt
from quad_sosm_control.flight_core import ControllerParams, FlightCore
from quad_sosm_control.mocap_input import PoseIn, TwistIn
from quad_sosm_control.safety import (ARM_CHECKS, TAKEOFF_CHECKS, CrashDetector, Fence, VehicleState,
                                      interlocks)
from quad_sosm_control.setpoints import Sampled
from quad_sosm_control.supervisor import FlightState

LEVEL = (1.0, 0.0, 0.0, 0.0)
ZERO = (0.0, 0.0, 0.0)
DT = 1 / 75
# The synthetic flights put the vehicle at hand-picked positions sample after sample (0.5 m apart, where a
# threshold is crossed): the input's jump and speed limits (their own tests in test_mocap_input) would
# reject them as implausible, so they are opened wide here.
P0 = ctrl_params()
P = dc.replace(P0, input=dc.replace(P0.input, max_jump_m=100.0, max_speed_mps=340.0))
S = P.safety                       # arena x, y in [-2, 2], z in [-0.3, 2.5]; margins 0.3 and 0.6


def params(**safety) -> ControllerParams:
    return dc.replace(P, safety=dc.replace(S, **safety))


def vstate(t, **kw):
    d = dict(stamp_s=t, heartbeat_age_s=0.2, stage_armed=False, stage_state="STANDBY", arm_ack_pending=False,
             battery_v=12.4, link_latency_s=None, killed=False)
    d.update(kw)
    return VehicleState(**d)


class Synth:
    """The flight core fed hand-made samples (pose + twist at one stamp) every 1/75 s."""

    def __init__(self, p: ControllerParams = P):
        self.core = FlightCore(p)
        self.t = 0.0
        self.cmd = None

    def sample(self, pos, q=LEVEL, vel=ZERO, omega=ZERO):
        self.t += DT
        c = self.core
        c.on_pose(PoseIn(self.t, "world", tuple(pos), q), self.t, self.t)
        self.cmd = c.on_twist(TwistIn(self.t, "world", tuple(vel), tuple(omega)), self.t, self.t)
        return self.cmd

    def reasons(self):
        return [t.reason for t in self.core.supervisor.transitions]

    def fly(self, vehicle=False):
        """Arm, take off along the reference (0.5 m/s to 1 m), FLYING at (0, 0, 1)."""
        c = self.core
        self.sample(ZERO)
        if vehicle:
            c.on_vehicle_state(vstate(self.t), self.t)
        assert c.arm(self.t) == (True, "armed")
        if vehicle:
            c.on_vehicle_state(vstate(self.t, stage_armed=True), self.t)
        assert c.takeoff(self.t) == (True, "taking off")
        t0 = self.t
        while c.state is FlightState.TAKING_OFF:
            z = min(1.0, 0.5 * (self.t + DT - t0))
            self.sample((0.0, 0.0, z), vel=(0.0, 0.0, 0.5 if z < 1.0 else 0.0))
            assert self.t - t0 < 5.0
        assert c.state is FlightState.FLYING


# --- interlocks ---------------------------------------------------------------------------------------
def rows(mocap_age=0.01, pos=(0.0, 0.0, 0.0), q=LEVEL, vehicle=None, now=10.0, takeoff=False, **safety):
    sp = dc.replace(S, **safety)
    r = interlocks(sp, 0.0, 0.05, 0.1, now, pos, q, mocap_age, vehicle, takeoff)
    return {c.name: c for c in r}


def failing(**kw):
    return sorted(n for n, c in rows(**kw).items() if not c.ok)


def test_every_interlock_passes_on_a_level_vehicle_on_the_ground_with_a_healthy_link():
    r = rows(vehicle=vstate(9.9, stage_armed=True), takeoff=True, require_vehicle_link=True)
    assert list(r) == list(TAKEOFF_CHECKS) and all(c.ok for c in r.values()), r
    assert list(rows()) == list(ARM_CHECKS)


@pytest.mark.parametrize("kw,bad,detail", [
    (dict(mocap_age=0.1001), "mocap_fresh", "no motion capture for 0.10 s"),
    (dict(mocap_age=math.inf), "mocap_fresh", "no motion capture received yet"),
    (dict(pos=(2.001, 0.0, 0.0)), "inside_arena", "x = 2.001 m beyond the arena's 2.000 m"),
    (dict(pos=(0.0, -2.01, 0.0)), "inside_arena", "y = -2.010 m below the arena's -2.000 m"),
    (dict(pos=(0.0, 0.0, 0.051)), "on_ground", "height 0.051 m"),
    (dict(pos=(0.0, 0.0, -0.051)), "on_ground", "height -0.051 m"),
    (dict(q=qt.from_axis_angle((1, 0, 0), 0.27)), "upright", "tilt 15.5° (limit 14.9°)"),
])
def test_each_arming_interlock_refuses_just_beyond_its_threshold(kw, bad, detail):
    assert failing(**kw) == [bad]
    assert detail in rows(**kw)[bad].detail


def test_thresholds_themselves_pass():
    assert failing(mocap_age=0.1, pos=(2.0, -2.0, 0.05)) == []
    assert failing(q=qt.from_axis_angle((0, 1, 0), 0.2599)) == []
    assert failing(pos=(0.0, 0.0, -0.05)) == []


def test_z_up_catches_a_y_up_world_and_an_upside_down_vehicle():
    # A rigid body whose z is the vehicle's up, streamed by a Y-up server: body z along world +y.
    y_up = qt.from_axis_angle((1, 0, 0), -math.pi / 2)
    assert qt.rotate(y_up, (0, 0, 1)) == pytest.approx((0, 1, 0), abs=1e-12)
    r = rows(q=y_up)
    assert not r["z_up"].ok and "world +y" in r["z_up"].detail and "Y-up" in r["z_up"].detail
    r = rows(q=qt.from_axis_angle((1, 0, 0), math.pi))
    assert not r["z_up"].ok and "world -z" in r["z_up"].detail and not r["upright"].ok
    # 44° of tilt: still z up (its largest component), but not upright
    assert failing(q=qt.from_axis_angle((1, 0, 0), math.radians(44))) == ["upright"]


def test_vehicle_link_interlocks():
    need = dict(require_vehicle_link=True)
    assert failing(**need) == ["stage_heartbeat", "vehicle_state"]
    assert failing(vehicle=vstate(10.0 - 0.51), **need) == ["stage_heartbeat", "vehicle_state"]   # stale (0.5 s)
    assert failing(vehicle=vstate(10.0 - 0.49), **need) == []
    assert failing(vehicle=vstate(10.0, heartbeat_age_s=None), **need) == ["stage_heartbeat"]
    # the heartbeat's age as reported, plus the age of the report: 2.3 + 0.3 > 2.5
    r = rows(vehicle=vstate(9.7, heartbeat_age_s=2.3), **need)
    assert not r["stage_heartbeat"].ok and "2.60 s ago" in r["stage_heartbeat"].detail
    assert failing(vehicle=vstate(9.7, heartbeat_age_s=2.19), **need) == []
    # not required: absent is fine; a reported battery is still checked
    assert failing() == [] and "not required" in rows()["vehicle_state"].detail
    assert failing(vehicle=vstate(10.0, battery_v=10.49)) == ["battery"]
    assert failing(vehicle=vstate(10.0, battery_v=10.5)) == []
    assert failing(vehicle=vstate(10.0, battery_v=None), **need) == []          # not reported: not checked


def test_take_off_interlocks_need_the_stage_armed_and_acknowledged_and_no_kill():
    need = dict(require_vehicle_link=True, takeoff=True)
    assert failing(vehicle=vstate(10.0, stage_armed=False), **need) == ["stage_armed"]
    assert failing(vehicle=vstate(10.0, stage_armed=True, arm_ack_pending=True), **need) == ["stage_armed"]
    assert failing(vehicle=vstate(10.0, stage_armed=True, killed=True), **need) == ["not_killed"]
    assert failing(vehicle=vstate(10.0, stage_armed=True), **need) == []
    assert failing(takeoff=True) == []                                           # not required


def test_the_flight_core_refusal_names_each_failing_check():
    s = Synth(params(require_vehicle_link=True))
    ok, why = s.core.arm(0.0)
    assert not ok and why.startswith("mocap_fresh: no motion capture received yet; inside_arena: no motion capture")
    s.sample((0.0, 0.0, 0.3))
    ok, why = s.core.arm(s.t)
    assert not ok and "on_ground: height 0.300 m" in why and "vehicle_state: no vehicle_state" in why
    assert "mocap_fresh" not in why and "upright" not in why
    preflight = {c.name: c.ok for c in s.core.preflight(s.t, takeoff=True)}
    assert list(preflight) == [*TAKEOFF_CHECKS, "preflight"]      # then the bringup's acknowledgement


def test_vehicle_state_json_is_checked_field_by_field():
    good = {"stamp_s": 1.0, "heartbeat_age_s": None, "stage_armed": None, "stage_state": None,
            "arm_ack_pending": False, "battery_v": None, "link_latency_s": None, "killed": False}
    assert VehicleState.from_json(json.dumps(good)).heartbeat_age_s is None
    for k, v, msg in (("stamp_s", None, "stamp_s = None"), ("battery_v", "12", "battery_v = '12'"),
                      ("killed", 0, "killed = 0"), ("stage_armed", "yes", "stage_armed")):
        with pytest.raises(ValueError, match=msg):
            VehicleState.from_json(json.dumps({**good, k: v}))
    with pytest.raises(ValueError, match="must be a finite number"):
        VehicleState.from_json(json.dumps({**good, "heartbeat_age_s": math.inf}))    # json writes Infinity
    with pytest.raises(ValueError, match="lacks killed"):
        VehicleState.from_json(json.dumps({k: v for k, v in good.items() if k != "killed"}))
    with pytest.raises(ValueError, match="not JSON"):
        VehicleState.from_json("{")


def test_the_controller_agrees_with_the_bridge_kill_and_with_a_stage_that_disarmed():
    s = Synth(params(require_vehicle_link=True))
    c = s.core
    s.sample(ZERO)
    c.on_vehicle_state(vstate(s.t), s.t)
    assert c.arm(s.t) == (True, "armed")
    ok, why = c.takeoff(s.t)
    assert not ok and why.startswith("stage_armed: stage armed False")
    c.on_vehicle_state(vstate(s.t, stage_armed=True), s.t)
    assert c.takeoff(s.t)[0]
    cmd = c.on_vehicle_state(vstate(s.t, stage_armed=True, killed=True), s.t)
    assert c.state is FlightState.EMERGENCY and cmd.thrust_n == 0.0 and cmd.source == "off"
    assert s.reasons()[-1] == "the bridge's ~/kill stopped the motors"
    # disarm, arm again: the bridge still says killed until it has seen the new ARMED: no new EMERGENCY
    assert c.disarm(s.t)[0] and c.arm(s.t)[0]
    assert c.on_vehicle_state(vstate(s.t, stage_armed=False, killed=True), s.t) is None
    assert c.state is FlightState.ARMED
    assert "not_killed: the bridge is killed" in c.takeoff(s.t)[1]
    c.on_vehicle_state(vstate(s.t, stage_armed=True), s.t)
    assert c.takeoff(s.t)[0]
    # the stage disarms itself in flight (its link-loss failsafe): the controller stops too
    c.on_vehicle_state(vstate(s.t, stage_armed=False, stage_state="CRITICAL"), s.t)
    assert c.state is FlightState.EMERGENCY and "stage reports disarmed (stage state CRITICAL)" in s.reasons()[-1]


# --- geofence --------------------------------------------------------------------------------------
def test_setpoints_and_trajectories_outside_the_fence_are_refused():
    s = Synth()
    s.fly()
    c = s.core
    ok, why = c.command_pose("world", (2.5, 0.0, 1.0), s.t)
    assert not ok and why == ("the setpoint leaves the geofence: x = 2.500 m beyond the arena's 2.000 m "
                              "(safety.arena_*_enu_m)")
    assert not c.command_pose("world", (0.0, 0.0, 2.6), s.t)[0]
    assert c.command_pose("world", (2.0, -2.0, 2.5), s.t) == (True, "ok")               # on the boundary
    n = c.refused_setpoints
    assert not c.set_trajectory(Sampled([0.0, 1.0], [(0, 0, 1), (0, 3, 1)]), s.t, s.t)[0]
    # points inside, but the cubic between them bulges out: 1.9 m at 3 m/s toward +x, stop at 1.9 m
    bulge = Sampled([0.0, 1.0], [(1.5, 0, 1), (1.9, 0, 1)], [(3.0, 0, 0), (0.0, 0, 0)])
    ok, why = c.set_trajectory(bulge, s.t, s.t)
    assert not ok and "x = 2.07" in why and c.refused_setpoints == n + 2
    assert c.set_trajectory(Sampled([0.0, 1.0], [(1.5, 0, 1), (1.9, 0, 1)], [(0.5, 0, 0), (0.0, 0, 0)]), s.t, s.t)[0]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_trajectory_extent_is_exact_against_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    ts = np.cumsum(rng.uniform(0.2, 1.0, 6))
    tr = Sampled(list(ts - ts[0]), [tuple(p) for p in rng.uniform(-1, 1, (6, 3))],
                 [tuple(v) for v in rng.uniform(-3, 3, (6, 3))])
    dense = np.array([tr.at(t).pos_enu for t in np.linspace(0.0, tr.duration_s, 20001)])
    lo, hi = tr.extent()
    # the exact extent contains every sample, and the samples come within their spacing's error of it
    # (near an extremum: |a| (Δt/2)² / 2 < 1e-6 m for |a| < 100 m/s² and Δt < 2e-4 s)
    assert np.all(dense >= np.array(lo) - 1e-12) and np.all(dense <= np.array(hi) + 1e-12)
    np.testing.assert_allclose(lo, dense.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(hi, dense.max(axis=0), atol=1e-6)


def test_fence_stages_hold_land_motors_off_at_hand_derived_positions():
    """Soft box x <= 2.0: hold at the boundary (re-armed 5 cm inside); 2.3: land; 2.6: motors off."""
    s = Synth()
    s.fly()
    c = s.core
    for x in (1.5, 1.9, 2.0):
        s.sample((x, 0.0, 1.0))
    assert c.state is FlightState.FLYING and c.reference_name == "hold" and len(s.reasons()) == 3
    s.sample((2.001, 0.1, 1.0))
    assert s.reasons()[-1] == "fence: x = 2.001 m beyond the arena's 2.000 m: holding at the boundary (2.00, 0.10, 1.00)"
    assert c.state is FlightState.FLYING and c.last_setpoint.pos_enu == (2.0, 0.1, 1.0)
    n = len(s.reasons())
    for x in (2.02, 1.96, 2.01):            # back 4 cm inside only: not re-armed
        s.sample((x, 0.1, 1.0))
    assert len(s.reasons()) == n
    s.sample((1.949, 0.1, 1.0))
    s.sample((2.01, 0.1, 1.0))
    assert len(s.reasons()) == n + 1 and "holding at the boundary" in s.reasons()[-1]
    s.sample((2.299, 0.1, 1.0))
    assert c.state is FlightState.FLYING
    s.sample((2.301, 0.1, 1.0))
    assert c.state is FlightState.LANDING and s.reasons()[-1] == "fence: x = 2.301 m beyond the arena's 2.300 m: landing"
    assert c.last_setpoint.pos_enu[:2] == (2.301, 0.1)        # lands where it is
    s.sample((2.599, 0.1, 0.9))
    assert c.state is FlightState.LANDING
    cmd = s.sample((2.601, 0.1, 0.9))
    assert c.state is FlightState.EMERGENCY and cmd.thrust_n == 0.0
    assert s.reasons()[-1] == "fence: x = 2.601 m beyond the arena's 2.600 m: motors off"


@pytest.mark.parametrize("axis,side", [(0, -1), (1, 1), (1, -1), (2, 1)])
def test_every_face_of_the_fence(axis, side):
    s = Synth()
    s.fly()
    bound = (S.arena_max_enu_m if side > 0 else S.arena_min_enu_m)[axis]
    p = [0.0, 0.0, 1.0]
    for margin, state in ((0.001, FlightState.FLYING), (0.301, FlightState.LANDING), (0.601, FlightState.EMERGENCY)):
        p[axis] = bound + side * margin
        s.sample(p)
        assert s.core.state is state, (margin, s.reasons()[-1])
        assert "xyz"[axis] + " = " in s.reasons()[-1]


def test_a_take_off_that_crosses_the_fence_ends_there_holding():
    """Arena top at the take-off height (1.0 m): a climb that overshoots it is FLYING, holding at 1.0 m."""
    s = Synth(params(arena_max_enu_m=(2.0, 2.0, 1.0)))
    s.sample(ZERO)
    assert s.core.arm(s.t)[0] and s.core.takeoff(s.t)[0]
    for z in (0.3, 0.6, 0.9, 1.001):
        s.sample((0.0, 0.0, z), vel=(0.0, 0.0, 0.5))
    assert s.core.state is FlightState.FLYING and s.core.last_setpoint.pos_enu == (0.0, 0.0, 1.0)
    assert s.reasons()[-1] == "fence: z = 1.001 m beyond the arena's 1.000 m: holding at the boundary (0.00, 0.00, 1.00)"


def test_config_is_checked_against_the_fence_and_the_vehicle():
    base = {f.name: getattr(P, f.name) for f in dc.fields(P)}

    def build(**kw):
        return ControllerParams(**{**base, **kw})
    with pytest.raises(ConfigError, match=r"safety.arena_max_enu_m .*take-off height \(1.0 m\)"):
        build(safety=dc.replace(S, arena_max_enu_m=(2.0, 2.0, 0.9)))
    with pytest.raises(ConfigError, match=r"impact_decel_mps2 = 30.0: must exceed .* = 38.2 m/s²"):
        build(safety=dc.replace(S, impact_decel_mps2=30.0))             # 12 N / 0.422 kg + 9.81
    with pytest.raises(ConfigError, match="trajectory.type = 'paper_loop': commands flips: needs safety.acrobatics"):
        build(trajectory=dc.replace(P.trajectory, type="paper_loop"))
    with pytest.raises(ConfigError, match="built-in waypoints leaves the geofence: x = 2.500 m"):
        build(trajectory=dc.replace(P.trajectory, type="waypoints", waypoints_enu_m=(0.0, 0.0, 1.0, 2.5, 0.0, 1.0)))
    with pytest.raises(ConfigError, match="built-in helix leaves the geofence: z = inf"):
        build(trajectory=dc.replace(P.trajectory, type="helix", circle_revolutions=0.0))
    with pytest.raises(ConfigError, match="crash_tilt_max_rad = 1.1: must exceed .* tracking.tilt_max_rad = 1.2"):
        build(mode="tracking", safety=dc.replace(S, crash_tilt_max_rad=1.1))
    with pytest.raises(ConfigError, match="fence_off_margin_m"):
        dc.replace(S, fence_off_margin_m=0.3)
    build(trajectory=dc.replace(P.trajectory, type="circle"))           # 0.5 m around (0, 0, 1): inside


# --- crash detection --------------------------------------------------------------------------------
def detector(**kw):
    return CrashDetector(dc.replace(S, **kw), P.supervisor.landed_speed_mps)


MOVING = (0.5, 0.0, 0.0)            # faster than landed_speed_mps: the lying rule stays out of the way


def run_detector(d, n, q=LEVEL, omega=ZERO, vel=MOVING, att=False, t0=0.0):
    """Feed n samples at 75 Hz; (time of the trip, reason) or (None, None)."""
    for k in range(n):
        t = t0 + k * DT
        why = d.update(t, vel, q, omega, att)
        if why:
            return t, why
    return None, None


def test_tilt_beyond_its_limit_for_longer_than_its_hold_trips():
    just_below = qt.from_axis_angle((1, 0, 0), S.crash_tilt_max_rad - 1e-3)
    assert run_detector(detector(), 300, q=just_below) == (None, None)
    t, why = run_detector(detector(), 300, q=qt.from_axis_angle((0.6, 0.8, 0), S.crash_tilt_max_rad + 1e-3))
    # first sample strictly more than 0.3 s after the first one beyond: 23 samples (23/75 = 0.307 s)
    assert t == pytest.approx(23 * DT) and why == "crash: tilt 75° beyond 74° for 0.31 s"


def test_upside_down_never_keeps_the_motors_running():
    t, why = run_detector(detector(), 300, q=qt.from_axis_angle((1, 0, 0), math.pi))
    assert t == pytest.approx(23 * DT) and "tilt 180°" in why


def test_body_rate_beyond_its_limit_for_longer_than_its_hold_trips():
    assert run_detector(detector(), 300, omega=(0.0, 0.0, 9.99)) == (None, None)
    t, why = run_detector(detector(), 300, omega=(6.0, 8.0, 0.01))      # |ω| = 10.000005
    assert t == pytest.approx(8 * DT) and why.startswith("crash: body rate 10.0 rad/s beyond 10.0 rad/s for 0.11 s")


def test_a_tilted_vehicle_that_does_not_move_is_lying_on_its_side():
    tilted = qt.from_axis_angle((1, 0, 0), S.arm_tilt_max_rad + 1e-3)
    assert run_detector(detector(), 300, q=tilted, vel=(0.0, 0.0, 0.1)) == (None, None)          # moving
    assert run_detector(detector(), 300, q=qt.from_axis_angle((1, 0, 0), S.arm_tilt_max_rad - 1e-3),
                        vel=ZERO) == (None, None)                                                 # upright
    t, why = run_detector(detector(), 300, q=tilted, vel=(0.0, 0.0, 0.0999))
    assert t == pytest.approx(76 * DT) and why == "crash: tilted 15° (beyond 15°) without moving for 1.01 s: lying on its side"


def test_impact_is_a_deceleration_no_thrust_can_give_from_a_speed_no_landing_has():
    """Hand values at 75 Hz: the window of 20 ms compares with the sample 2 back (26.7 ms)."""
    def hit(v0, v1):
        d = detector()
        out = [d.update(k * DT, v0, LEVEL, ZERO, False) for k in range(5)]
        out += [d.update((5 + k) * DT, v1, LEVEL, ZERO, False) for k in range(3)]
        return [w for w in out if w]
    why = hit((2.0, 0.0, 0.0), ZERO)
    assert why and why[0] == ("impact: deceleration 75 m/s² from 2.00 m/s to 0.00 m/s in 0.027 s "
                              "(limit 50.0 m/s² from 1.0 m/s)")
    assert hit((0.0, 0.0, -0.99), ZERO) == []                 # a hard landing below 1 m/s: not an impact
    assert hit((1.2, 0.0, 0.0), ZERO) == []                   # 45 m/s²: what a (strong) vehicle could do
    assert hit((0.0, 0.0, 2.0), (0.0, 0.0, 4.0)) == []        # accelerating is no impact
    # noise of a 1 kHz mocap (0.01 m/s per axis) at 3 m/s never trips it
    d, rng = detector(), np.random.default_rng(4)
    assert not any(d.update(k * 1e-3, tuple(np.array([3.0, 0, 0]) + rng.normal(0, 0.01, 3)), LEVEL, ZERO, False)
                   for k in range(5000))


def test_acrobatics_suspend_tilt_rate_and_lying_and_the_recovery_window_ends():
    inverted, fast = qt.from_axis_angle((1, 0, 0), math.pi), (31.4, 0.0, 0.0)
    d = detector(acrobatics=True)
    assert run_detector(d, 75, q=inverted, omega=fast, vel=ZERO, att=True) == (None, None)
    # after the reference stops commanding the attitude: 1.0 s of recovery, then the limits are back
    t, why = run_detector(d, 300, q=inverted, omega=fast, t0=75 * DT)
    assert t == pytest.approx(75 * DT + 1.0 + 9 * DT, abs=DT + 1e-9) and "body rate" in why
    # without safety.acrobatics a reference that commands the attitude suspends nothing
    assert run_detector(detector(), 300, q=inverted, omega=fast, att=True)[0] == pytest.approx(8 * DT)


def test_a_vehicle_lying_tilted_in_flight_is_stopped():
    """The HIL run that lay at -61° roll with saturated torque for 50 s, FLYING: 61° is below the tilt
    limit (74°: tracking mode may command 69°), but it does not move: stopped 1 s later."""
    s = Synth()
    s.fly()
    lying = qt.from_axis_angle((1, 0, 0), math.radians(-61))
    t0 = s.t + DT
    while s.core.state is FlightState.FLYING and s.t < t0 + 3.0:
        s.sample((0.0, 0.1, 0.12), q=lying)
    assert s.core.state is FlightState.EMERGENCY and s.cmd.thrust_n == 0.0
    assert s.reasons()[-1] == "crash: tilted 61° (beyond 15°) without moving for 1.01 s: lying on its side"
    assert s.t == pytest.approx(t0 + 76 * DT)


# --- take-off abort and touchdown ----------------------------------------------------------------------
def test_a_take_off_that_does_not_leave_the_ground_is_aborted():
    s = Synth()
    s.sample(ZERO)
    assert s.core.arm(s.t)[0] and s.core.takeoff(s.t)[0]
    t0 = s.t
    while s.core.state is FlightState.TAKING_OFF and s.t < t0 + 5.0:
        s.sample((0.0, 0.0, 0.049))                       # props off, a tether, a Y-up world: no climb
    assert s.core.state is FlightState.DISARMED and s.cmd.thrust_n == 0.0
    assert s.t == pytest.approx(t0 + S.takeoff_abort_s, abs=DT)
    assert s.reasons()[-1].startswith("take-off aborted: risen 0.049 m (less than 0.05 m) 2.0")
    s2 = Synth()
    s2.sample(ZERO)
    s2.core.arm(s2.t), s2.core.takeoff(s2.t)
    for _ in range(300):
        s2.sample((0.0, 0.0, 0.051))                      # slow, but it left the ground
    assert s2.core.state is FlightState.TAKING_OFF


def land(sim_p, ctrl_p, before_landing=None):
    f = OfflineFlight(sim_p, ctrl_p)
    f.run_until(0.5)
    assert f.core.arm(f.sim.t_s)[0] and f.core.takeoff(f.sim.t_s)[0]
    f.run_until(8.0)
    assert f.core.state is FlightState.FLYING
    if before_landing:
        before_landing(f)
    assert f.core.land(f.sim.t_s)[0]
    contact = []
    f.run_until(20.0, lambda fl: contact.append(fl.sim.t_s) if fl.sim.plant.on_ground and not contact else None)
    tr = f.core.supervisor.transitions[-1]
    return f, tr, contact[0] if contact else None


@pytest.mark.parametrize("mode", ["paper", "tracking"])
def test_landing_disarms_at_touchdown(mode):
    """Disarmed landed_hold_s (0.5 s) after touchdown, ± one 10 ms watchdog step of the contact record and
    the approach: the condition starts when the vehicle has stopped within millimetres of the ground."""
    files = CTRL_FILES if mode == "paper" else TRACKING_FILES
    f, tr, contact = land(sim_params(), config.load_controller(files))
    assert tr.new == "DISARMED/NONE" and tr.reason == "landed: touchdown detected"
    assert contact is not None and contact - 0.2 < tr.t_s < contact + 0.5 + 0.2
    assert f.sim.plant.on_ground


TRACKING_FILES = [CONFIG / "controller_tracking_75hz.yaml", CONFIG / "controller_sim.yaml"]


@pytest.mark.parametrize("files,light", [(TRACKING_FILES, 0.9), (TRACKING_FILES, 0.8), (CTRL_FILES, 0.9),
                                         (CTRL_FILES, 0.8)])
def test_touchdown_is_never_found_in_the_air_of_a_vehicle_lighter_than_its_model(files, light):
    """A vehicle 10 or 20 % lighter than the controller's mass hovers at 0.9 or 0.8 m g, below the
    nominal touchdown thrust (0.95 m g): the rule compares with the hover thrust measured in flight.
    Tracking mode (integral) lands and disarms on the ground. Paper mode (eq. 44, no integral) settles
    0.1 g/l2 = 0.25 m (0.49 m) above its reference, i.e. 4.5 cm above the ground (29 cm) at the end of
    the landing ramp: 4.5 cm counts as landed (landed_height_m), 29 cm does not (it stays LANDING:
    docs/design.md, a limit of paper mode)."""
    sp = sim_params()
    sp = dc.replace(sp, vehicle=dc.replace(sp.vehicle, mass_kg=light * sp.vehicle.mass_kg))
    f, tr, contact = land(sp, config.load_controller(files))
    z_at = next(p[2] for t, p in zip(reversed(f.log.t_s), reversed(f.log.pos_enu)) if t <= tr.t_s)
    if files is CTRL_FILES and light == 0.8:
        assert f.core.state is FlightState.LANDING and f.sim.state.pos_w[2] == pytest.approx(0.29, abs=0.02)
        return
    assert tr.reason == "landed: touchdown detected" and z_at < P.supervisor.landed_height_m
    if files is TRACKING_FILES:
        assert contact is not None and tr.t_s > contact


def test_touchdown_on_ground_higher_than_configured():
    """The controller believes the ground 0.5 m lower than it is (a landing on a platform): the old rule
    (low above the configured ground) never disarmed; touchdown does."""
    def lower_ground(f):
        f.core.set_params(dc.replace(P, supervisor=dc.replace(P.supervisor, ground_height_m=-0.25)))
    f, tr, contact = land(sim_params(), P, lower_ground)
    assert tr.reason == "landed: touchdown detected" and contact is not None and contact < tr.t_s < contact + 0.8


# --- closed loops: a flip, and the paper's loop flown on purpose -------------------------------------------
def test_a_flip_by_a_torque_disturbance_ends_motors_off_within_half_a_second():
    """Hover at 1 m, then 1 N·m of roll torque (twice the controller's limit): 476 rad/s² open loop, at
    least 238 against the clipped torque: 10 rad/s within 42 ms, plus the rate hold (0.1 s), the mocap
    latency (10 ms) and a sample (13 ms): EMERGENCY within ~0.17 s; the motors' 30 ms lag then takes
    their thrust below 1 % of hover in 0.14 s. Stated bound: below 1 % within 0.5 s of the onset."""
    f = OfflineFlight(sim_params(), P)
    f.run_until(0.5)
    assert f.core.arm(f.sim.t_s)[0] and f.core.takeoff(f.sim.t_s)[0]
    f.run_until(8.0)
    onset = f.sim.t_s
    f.sim.disturbances = Disturbances(dc.replace(f.sim.params.disturbances, torque_b_nm=(1.0, 0.0, 0.0)))
    off = []
    f.run_until(onset + 2.0, lambda fl: off.append(fl.sim.t_s) if not off and max(fl.sim.motors.thrust_n) < 0.01 * 0.422 * 9.81 / 4 else None)
    tr = [t for t in f.core.supervisor.transitions if t.new.startswith("EMERGENCY")]
    assert tr and tr[0].reason.startswith("crash: body rate"), f.core.supervisor.transitions[-1]
    assert tr[0].t_s - onset < 0.25
    assert off and off[0] - onset < 0.5
    print(f"flip: crash detected {tr[0].t_s - onset:.3f} s after the onset, motors < 1 % {off[0] - onset:.3f} s after")


def test_the_papers_loop_flown_on_purpose_is_not_tripped():
    """trajectory.type paper_loop with safety.acrobatics, at the paper's setting (1 kHz mocap, no latency,
    ideal actuators, the paper's gains, arena 12 m high): 4 flips at 5 Hz (31 rad/s, upside down),
    recovered, never EMERGENCY. The same samples fed to a detector without the suspension trip it within
    0.2 s of the loop's start: the test can fail."""
    sp = sim_params(rate_hz=1000.0, latency_s=0.0, jitter_s=0.0, driver_poll_hz=1000.0)   # no driver between: every sample
    sp = dc.replace(sp, motors=dc.replace(sp.motors, model="ideal"))
    cp = config.load_controller(CTRL_FILES + [CONFIG / "paper_gains_1khz.yaml"])
    cp = dc.replace(cp, safety=dc.replace(cp.safety, acrobatics=True, arena_max_enu_m=(2.0, 2.0, 12.0)),
                    supervisor=dc.replace(cp.supervisor, torque_max_nm=(50.0, 50.0, 50.0)),   # the paper: tens of N·m
                    trajectory=dc.replace(cp.trajectory, type="paper_loop"))
    f = OfflineFlight(sp, cp)
    seen = []
    real = f.core.crash.update

    def spy(t, vel, q, omega, att):
        seen.append((t, vel, q, omega, att))
        return real(t, vel, q, omega, att)
    f.core.crash.update = spy
    f.run_until(0.3)
    assert f.core.arm(f.sim.t_s)[0] and f.core.takeoff(f.sim.t_s)[0]
    f.run_until(24.0)
    states = {t.new.split("/")[0] for t in f.core.supervisor.transitions}
    assert "EMERGENCY" not in states and f.core.state is FlightState.FLYING, f.core.supervisor.transitions[-1]
    loop = [(t, q) for t, _, q, _, att in seen if att]
    assert len(loop) > 700                                         # 0.8 s at 1 kHz
    assert min(q[0] for _, q in loop) < -0.99 and max(qt.tilt_rad(q) for _, q in loop) > 3.1   # upside down
    assert math.dist(f.sim.state.pos_w, (0.0, 0.0, cp.trajectory.paper_loop.recover_height_m)) < 1.0
    plain = CrashDetector(dc.replace(cp.safety, acrobatics=False), cp.supervisor.landed_speed_mps)
    trip = next((t for t, *a in seen if plain.update(t, *a)), None)
    assert trip is not None and trip - loop[0][0] < 0.2          # rate beyond 10 rad/s for 0.1 s


def test_the_mission_client_waits_for_the_vehicle_link_then_for_the_stage_to_acknowledge_arm():
    """HIL: the controller refuses to arm before the stage beats and to take off before it acknowledged
    ARM; the mission asks for neither before (a refusal would end it)."""
    from helpers import mission_params
    from quad_bringup.mission import Mission
    m = Mission(mission_params())
    assert m.step(0.0, "DISARMED", ZERO, True, link_ok=False, stage_armed=False) == []
    assert [a.kind for a in m.step(0.1, "DISARMED", ZERO, True, link_ok=True, stage_armed=False)] == ["arm"]
    assert m.step(0.2, "ARMED", ZERO, True, link_ok=True, stage_armed=False) == []
    assert [a.kind for a in m.step(0.3, "ARMED", ZERO, True, link_ok=True, stage_armed=True)] == ["takeoff"]
    assert m.failed is None


def test_the_input_cannot_hide_a_tumble_from_the_crash_detector():
    """A plausibility limit below a tumbling vehicle's rates would reject exactly the samples the crash
    detector needs (found when the input's limit was 35 rad/s: the 1 N·m flip went unseen for 0.4 s)."""
    with pytest.raises(ConfigError, match="input.max_angular_rate_rps .*crash unseen"):
        dc.replace(P, input=dc.replace(P.input, max_angular_rate_rps=2.0 * S.crash_rate_max_rps))


@pytest.mark.parametrize("seed", [1, 2])
def test_quintic_trajectory_extent_holds_the_path_and_is_tight_when_finely_sampled(seed):
    """With accelerations the extent is the box of the Bernstein control points: it holds every densely
    sampled point (convex hull), and for a smooth path sampled at 50 Hz (a figure eight, as the mission's
    circle) it exceeds the dense extent by < 0.1 mm (h² |a| / 20 ≤ 1e-4 m with h = 0.02 s, |a| ≤ 4.9 m/s²)."""
    rng = np.random.default_rng(seed)
    ts = np.cumsum(rng.uniform(0.2, 1.0, 6))
    tr = Sampled(list(ts - ts[0]), [tuple(p) for p in rng.uniform(-1, 1, (6, 3))],
                 [tuple(v) for v in rng.uniform(-3, 3, (6, 3))], [tuple(a) for a in rng.uniform(-5, 5, (6, 3))])
    dense = np.array([tr.at(t).pos_enu for t in np.linspace(0.0, tr.duration_s, 20001)])
    lo, hi = tr.extent()
    assert np.all(dense >= np.array(lo) - 1e-12) and np.all(dense <= np.array(hi) + 1e-12)
    w = 2 * np.pi / 4.0
    t = np.arange(0.0, 4.0 + 1e-9, 0.02)
    pos = np.stack([np.sin(w * t), 0.5 * np.sin(2 * w * t), 1.0 + 0.0 * t], axis=1)
    vel = np.stack([w * np.cos(w * t), w * np.cos(2 * w * t), 0.0 * t], axis=1)
    acc = np.stack([-w * w * np.sin(w * t), -2 * w * w * np.sin(2 * w * t), 0.0 * t], axis=1)
    eight = Sampled(list(t), [tuple(p) for p in pos], [tuple(v) for v in vel], [tuple(a) for a in acc])
    dense = np.array([eight.at(x).pos_enu for x in np.linspace(0.0, 4.0, 40001)])
    lo, hi = eight.extent()
    assert np.all(dense >= np.array(lo) - 1e-12) and np.all(dense <= np.array(hi) + 1e-12)
    np.testing.assert_allclose(lo, dense.min(axis=0), atol=1e-4)
    np.testing.assert_allclose(hi, dense.max(axis=0), atol=1e-4)
