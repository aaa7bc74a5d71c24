"""Everything the controller node does, without ROS: mocap input -> supervisor and safety layer -> reference ->
SOSM (paper frames) -> limited body wrench (FLU). The node only converts messages and publishes.

Time: ``now_s`` is the node's ROS clock (/clock in simulation): transitions, request times and
setpoint start times are on it. ``rx_s`` is the receive clock (monotonic: the steady clock on a real
flight, the ROS clock with use_sim_time): the mocap age, and so every failsafe stage and arming check,
is measured on it, from the moment the last accepted sample was received, whatever its stamp says
(mocap_input.py). References are evaluated at each sample's stamp brought onto the local clock
(``MocapState.t_s``). The controller computes once per accepted pose (event-driven), with the
measured sample interval; ``tick`` is the watchdog, called from a timer, which produces the failsafe
commands when the poses stop.

Command stamps are on the motion-capture stamps' time base: a command computed from a pose carries its
stamp; a command made without one (watchdog, emergency stop) carries the last accepted pose's stamp
plus the receive-clock time since it was received (``command_stamp_s``). So the command stream stays in
order on one clock even when the stamps are the mocap PC's clock 3 s off (the bridge checks both).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quad_common.config import ConfigError, Validated, param
from quad_common.stamps import stamp_to_s

from . import frames
from .gains import SosmGains
from .mocap_input import MocapInput, MocapInputParams, MocapState, PoseIn, TwistIn
from .quaternion import Vec3
from .safety import (ARM_CHECKS, FENCE_LAND, FENCE_OFF, FENCE_SOFT, Check, CrashDetector, Fence, SafetyParams,
                     VehicleState, interlocks, preflight_row, refusal)
from .setpoints import Hold, Sampled, Setpoint, TrajectoryParams, make_builtin, pose_setpoint, takeoff_landing
from .control_api import AttitudeTarget, State, Target
from .flatness import FlatPoint
from .predictor import Compensated, Predictor
from .sosm import Measurement, Output, Reference, SosmController
from .supervisor import AIRBORNE, Failsafe, FlightState, Supervisor, SupervisorParams
from .tracking import TrackingParams, TrackingSosm

ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ControllerParams(Validated):
    """The controller node's whole parameter set (params-file section ``sosm_controller``)."""

    rigid_body: str = param("motion-capture rigid body: topics /vrpn_mocap/<rigid_body>/pose and /twist")
    input: MocapInputParams
    mode: str = param("'paper': eqs. 7-20, 38, 44 as written (regulation); 'tracking': the SOSM attitude loop "
                      "driven by q_d, Ω_d from the reference (tracking.py, docs/tracking-mode.md)",
                      choices=("paper", "tracking"))
    gains: SosmGains
    tracking: TrackingParams
    supervisor: SupervisorParams
    safety: SafetyParams
    trajectory: TrajectoryParams
    watchdog_period_s: float = param("period of the motion-capture watchdog timer", "s", lo=0.001, hi=0.5)
    diagnostics_period_s: float = param("period of /diagnostics", "s", lo=0.05, hi=60.0)
    publish_internal_signals: bool = param("publish S_q, σ, q_e, τ_a, τ_p and the reference for plots")

    def _validate(self) -> None:
        """The safety limits against the rest of the set: each would otherwise trip, or never trip, in
        normal flight."""
        s, sup, g = self.safety, self.supervisor, self.gains

        def fail(name: str, value, why: str):
            raise ConfigError(f"ControllerParams.{name} = {value!r}: {why}")
        lo_z, hi_z = s.arena_min_enu_m[2], s.arena_max_enu_m[2]
        if not lo_z <= sup.ground_height_m < sup.ground_height_m + sup.takeoff_height_m <= hi_z:
            fail("safety.arena_max_enu_m", s.arena_max_enu_m, f"the ground ({sup.ground_height_m} m) and the take-off "
                 f"height ({sup.ground_height_m + sup.takeoff_height_m} m) must lie within the arena's z range")
        a_max = sup.thrust_max_n / g.mass_kg + g.gravity_mps2
        if s.impact_decel_mps2 <= a_max:
            fail("safety.impact_decel_mps2", s.impact_decel_mps2, f"must exceed what the motors can do, "
                 f"supervisor.thrust_max_n / m + g = {a_max:.1f} m/s², or flying trips it")
        if self.mode == "tracking" and s.crash_tilt_max_rad <= self.tracking.tilt_max_rad:
            fail("safety.crash_tilt_max_rad", s.crash_tilt_max_rad,
                 f"must exceed the tilt tracking mode may command, tracking.tilt_max_rad = {self.tracking.tilt_max_rad}")
        # The input must not reject as implausible what the crash detector has to see: a tumbling vehicle
        # passes its rate limit within tens of ms and goes on spinning up (a 1 N·m flip: 45 rad/s in 0.15 s).
        if self.input.max_angular_rate_rps < 3.0 * s.crash_rate_max_rps:
            fail("input.max_angular_rate_rps", self.input.max_angular_rate_rps, f"must be at least 3 x "
                 f"safety.crash_rate_max_rps = {3.0 * s.crash_rate_max_rps:g} rad/s: samples of a vehicle "
                 f"tumbling past the crash limit would be rejected as implausible, and the crash unseen")
        if self.trajectory.type == "paper_loop" and not s.acrobatics:
            fail("trajectory.type", "paper_loop", "commands flips: needs safety.acrobatics true (the crash "
                 "detector's tilt and rate limits are suspended while it commands the attitude)")
        # The start of the paper's loop is wherever take-off ended (inside the arena): its heights are checked here.
        mid = tuple((a + b) / 2 for a, b in zip(s.arena_min_enu_m, s.arena_max_enu_m))
        extent = builtin_extent(self.trajectory, mid)
        why = extent and Fence(s).refuse(*extent, f"the built-in {self.trajectory.type}")
        if why:
            fail("trajectory.type", self.trajectory.type, why)


def builtin_extent(p: TrajectoryParams, start_enu: Vec3) -> tuple[Vec3, Vec3] | None:
    """The box the built-in trajectory ``p.type`` stays in when started at ``start_enu`` (None for
    'none'); only the paper's loop depends on the start (its x, y; its heights are absolute)."""
    inf = math.inf
    if p.type == "hover":
        return p.hover_enu_m, p.hover_enu_m
    if p.type == "waypoints":
        w = p.waypoints_enu_m
        pts = [w[i:i + 3] for i in range(0, len(w), 3)]
        return tuple(min(q[k] for q in pts) for k in range(3)), tuple(max(q[k] for q in pts) for k in range(3))
    if p.type in ("circle", "helix"):
        c, r = p.circle_center_enu_m, p.circle_radius_m
        climb = p.helix_climb_mps if p.type == "helix" else 0.0
        if climb == 0.0:
            dz = 0.0
        elif p.circle_revolutions == 0.0:
            dz = math.copysign(inf, climb)      # a helix flown forever climbs without end
        else:
            dz = climb * (p.circle_revolutions * p.circle_period_s + p.circle_period_s / 2)
        return (c[0] - r, c[1] - r, c[2] + min(0.0, dz)), (c[0] + r, c[1] + r, c[2] + max(0.0, dz))
    if p.type == "paper_loop":
        lp = p.paper_loop
        z = (lp.rise_height_m, lp.recover_height_m)       # absolute heights (references.py)
        return (start_enu[0], start_enu[1], min(z)), (start_enu[0], start_enu[1], max(z))
    return None


@dataclass(frozen=True, slots=True)
class Command:
    """What the node publishes on command_wrench (body FLU)."""

    stamp_s: float           # stamp of the pose it was computed from; FlightCore.command_stamp_s without one
    thrust_n: float          # force.z [N]
    torque_flu: Vec3         # [N·m]
    source: str              # control | idle | failsafe_level | failsafe_descend | off
    state: FlightState
    failsafe: Failsafe
    output: Output | None = None          # SOSM internals (paper frames) when source == control
    ref_pos_enu: Vec3 | None = None
    saturated: bool = False


class FlightCore:
    def __init__(self, params: ControllerParams):
        self.params = params
        self.input = MocapInput(params.input)
        self.supervisor = Supervisor(params.supervisor)
        self.tracker = TrackingSosm(params.gains, params.tracking) if params.mode == "tracking" else None
        # one SOSM state either way: tracking mode drives the same attitude law
        self.sosm = self.tracker.sosm if self.tracker is not None else SosmController(params.gains)
        # tracking mode: the law acts on the state when its command takes effect (tracking.predictor; with
        # it disabled and no lead, the law's own command exactly); every command sent goes into its history
        self.compensated = None if self.tracker is None else Compensated(self.tracker, Predictor(
            params.tracking.predictor, params.gains.mass_kg, params.gains.gravity_mps2,
            params.supervisor.ground_height_m))
        self._source = Hold(ZERO)
        self._source_name = "hold"
        self._source_t0 = 0.0
        self._source_id = 0
        self.last_setpoint: Setpoint | None = None
        self.commands = 0
        self.saturated = 0
        self.non_finite_outputs = 0
        self.refused_setpoints = 0
        self.refused_link_latencies = 0      # vehicle_state link latencies outside the predictor's range
        # safety layer (safety.py)
        self.fence = Fence(params.safety)
        self.crash = CrashDetector(params.safety, params.supervisor.landed_speed_mps)
        self.vehicle: VehicleState | None = None     # the bridge's vehicle_state, newest
        self._vehicle_killed = False
        self.preflight_passed_s: float | None = None   # the bringup's acknowledgement (safety.require_preflight)
        self._fence_armed = True                       # the next soft-boundary crossing holds
        self._takeoff_from: tuple[float, float] | None = None   # (stamp, z) where the take-off began
        self._takeoff_rise_m = 0.0
        self._last_thrust_n = math.inf                 # the last control command's thrust (touchdown)
        self.hover_thrust_n = params.gains.mass_kg * params.gains.gravity_mps2   # measured in FLYING

    # --- parameters -------------------------------------------------------------------------
    def set_params(self, params: ControllerParams) -> None:
        """Swap the parameter set between two steps; the controller's state is kept."""
        self.params = params
        self.input.params = params.input
        self.supervisor.params = params.supervisor
        self.fence = Fence(params.safety)
        self.crash.p, self.crash.still_speed_mps = params.safety, params.supervisor.landed_speed_mps
        self.sosm.set_gains(params.gains)
        if self.tracker is not None:
            self.tracker.gains, self.tracker.params = params.gains, params.tracking
            self.compensated.predictor.set_params(params.tracking.predictor)

    def set_link_latency(self, latency_s: float | None) -> bool:
        """The radio's measured one-way latency (the bridge's vehicle_state.link_latency_s) replaces the
        configured one in the predictor; None: back to it. False: refused (not finite or out of range)."""
        return self.compensated is not None and self.compensated.predictor.set_measured_link_latency(latency_s)

    # --- time and state ---------------------------------------------------------------------
    @property
    def state(self) -> FlightState:
        return self.supervisor.state

    def mocap_age_s(self, rx_s: float) -> float:
        """Receive-clock time since the last accepted sample was received."""
        last = self.input.last
        return math.inf if last is None else rx_s - last.rx_s

    def _mocap_refusal(self, ok_why: tuple[bool, str], rx_s: float) -> tuple[bool, str]:
        """A refusal for stale mocap says why the input accepts nothing, when it can tell."""
        ok, why = ok_why
        if not ok and self.mocap_age_s(rx_s) > self.params.supervisor.arm_mocap_max_age_s:
            detail = self.input.explain()
            if detail is not None:
                return False, f"{why}: {detail}"
        return ok, why

    def _last_z(self) -> float | None:
        last = self.input.last
        return None if last is None else last.pos_enu[2]

    def _start(self, source, t_s: float) -> None:
        self._source = source
        self._source_name = source.name
        self._source_t0 = t_s
        self._source_id += 1

    @property
    def reference_name(self) -> str:
        return self._source_name

    # --- requests ---------------------------------------------------------------------------
    def preflight(self, now_s: float, takeoff: bool = False, rx_s: float | None = None) -> list[Check]:
        """Every arming interlock (and with ``takeoff`` the take-off ones) as (name, ok, detail) rows, then
        the bringup's acknowledgement (``preflight``); the mocap age on the receive clock ``rx_s`` (default
        ``now_s``)."""
        p, last = self.params, self.input.last
        sup = p.supervisor
        return interlocks(p.safety, sup.ground_height_m, sup.landed_height_m, sup.arm_mocap_max_age_s, now_s,
                          None if last is None else last.pos_enu, None if last is None else last.q_enu_flu,
                          self.mocap_age_s(now_s if rx_s is None else rx_s), self.vehicle, takeoff) + [
            preflight_row(p.safety, self.preflight_passed_s)]

    def acknowledge_preflight(self, now_s: float, rx_s: float | None = None) -> tuple[bool, str]:
        """The bringup's preflight report passed. Taken only while every arming interlock passes here too
        (an acknowledgement cannot stand in for a check); it holds until the controller restarts."""
        why = refusal([c for c in self.preflight(now_s, rx_s=rx_s) if c.name in ARM_CHECKS])
        if why is not None:
            return False, f"preflight not acknowledged: {why}"
        self.preflight_passed_s = now_s
        return True, "preflight acknowledged: arming is unlocked"

    def arm(self, now_s: float, rx_s: float | None = None) -> tuple[bool, str]:
        rx = now_s if rx_s is None else rx_s
        res = self._mocap_refusal(self.supervisor.request_arm(now_s, self.preflight(now_s, rx_s=rx)), rx)
        if res[0]:
            self.crash.reset()
        return res

    def disarm(self, now_s: float, rx_s: float | None = None) -> tuple[bool, str]:
        return self.supervisor.request_disarm(now_s)

    def takeoff(self, now_s: float, rx_s: float | None = None) -> tuple[bool, str]:
        rx = now_s if rx_s is None else rx_s
        ok, why = self._mocap_refusal(self.supervisor.request_takeoff(now_s, self.preflight(now_s, True, rx)), rx)
        if ok:
            p = self.params.supervisor
            x, y, z = self.input.last.pos_enu
            target = (x, y, p.ground_height_m + p.takeoff_height_m)
            self._start(takeoff_landing(self.params.trajectory, (x, y, z), target, p.takeoff_speed_mps),
                        self.input.last.t_s)
            self._reset_law()   # activation: t0 of eq. 15, σ = 0
            self._takeoff_from, self._takeoff_rise_m = (self.input.last.t_s, z), 0.0
            g = self.params.gains
            self.hover_thrust_n = g.mass_kg * g.gravity_mps2
        return ok, why

    def land(self, now_s: float) -> tuple[bool, str]:
        ok, why = self.supervisor.request_land(now_s)
        if ok:
            self._start_landing(self.input.last)
        return ok, why

    def _start_landing(self, st: MocapState) -> None:
        p = self.params.supervisor
        x, y, z = st.pos_enu
        self._start(takeoff_landing(self.params.trajectory, (x, y, z),
                                    (x, y, p.ground_height_m - p.landing_target_below_m), p.landing_speed_mps),
                    st.t_s)

    def command_stamp_s(self, rx_s: float, now_s: float) -> float:
        """The stamp of a command made at receive time ``rx_s`` without a pose: the last accepted pose's
        stamp plus the receive-clock time since it (before any pose: the ROS clock plus the offset)."""
        last = self.input.last
        if last is None:
            return now_s + self.input.offset_s
        return last.stamp_s + max(0.0, rx_s - last.rx_s)

    def emergency_stop(self, now_s: float, rx_s: float | None = None) -> tuple[tuple[bool, str], Command]:
        res = self.supervisor.emergency_stop(now_s)
        stamp = self.command_stamp_s(now_s if rx_s is None else rx_s, now_s)
        return res, self._zero(stamp, "off", sent_s=stamp)

    def set_pose_setpoint(self, pos_enu: Vec3, now_s: float) -> tuple[bool, str]:
        if self.state is not FlightState.FLYING:
            self.refused_setpoints += 1
            return False, f"{self.state.value}: setpoints are taken in FLYING"
        if not all(math.isfinite(v) for v in pos_enu):
            self.refused_setpoints += 1
            return False, "non-finite setpoint"
        why = self.fence.refuse(pos_enu, pos_enu, "the setpoint")
        if why is not None:
            self.refused_setpoints += 1
            return False, why
        here = self.last_setpoint.pos_enu if self.last_setpoint is not None else self.input.last.pos_enu
        self._start(pose_setpoint(self.params.trajectory, here, tuple(pos_enu)), now_s)
        return True, "ok"

    def set_trajectory(self, traj: Sampled, start_s: float, now_s: float) -> tuple[bool, str]:
        if self.state is not FlightState.FLYING:
            self.refused_setpoints += 1
            return False, f"{self.state.value}: trajectories are taken in FLYING"
        why = self.fence.refuse(*traj.extent(), "the trajectory")
        if why is not None:
            self.refused_setpoints += 1
            return False, why
        self._start(traj, start_s)
        return True, "ok"

    def command_pose(self, frame_id: str, pos_enu: Vec3, now_s: float) -> tuple[bool, str]:
        """A command_pose message (REP 147): the world frame or none."""
        if frame_id not in ("", self.params.input.world_frame_id):
            self.refused_setpoints += 1
            return False, f"frame_id {frame_id!r}"
        return self.set_pose_setpoint(pos_enu, now_s)

    def command_trajectory(self, msg, now_s: float) -> tuple[bool, str]:
        """A command_trajectory message: anything shaped like trajectory_msgs/MultiDOFJointTrajectory
        (the node's rclpy message, or the same message decoded from a bag). Starts at its header
        stamp (now when zero); velocities are used when every point has one, and accelerations as well
        when every point also has one (quintic Hermite: jerk and snap for the feed-forward)."""
        try:
            times = [stamp_to_s(pt.time_from_start) for pt in msg.points]
            pos = [(pt.transforms[0].translation.x, pt.transforms[0].translation.y, pt.transforms[0].translation.z)
                   for pt in msg.points]
            vel = acc = None
            if all(len(pt.velocities) for pt in msg.points):
                vel = [(pt.velocities[0].linear.x, pt.velocities[0].linear.y, pt.velocities[0].linear.z)
                       for pt in msg.points]
                if all(len(pt.accelerations) for pt in msg.points):
                    acc = [(pt.accelerations[0].linear.x, pt.accelerations[0].linear.y, pt.accelerations[0].linear.z)
                           for pt in msg.points]
            if not all(math.isfinite(v) for pts in (pos, vel or (), acc or ()) for pt in pts for v in pt):
                raise ValueError("non-finite point")
            traj = Sampled(times, pos, vel, acc)
        except (IndexError, ValueError) as e:
            self.refused_setpoints += 1
            return False, str(e)
        return self.set_trajectory(traj, stamp_to_s(msg.header.stamp) or now_s, now_s)

    def start_builtin(self, now_s: float) -> tuple[bool, str]:
        src = make_builtin(self.params.trajectory, self.input.last.pos_enu)
        if src is None:
            return False, "trajectory.type is none"
        if self.state is not FlightState.FLYING:
            return False, f"{self.state.value}: trajectories are taken in FLYING"
        why = self.fence.refuse(*builtin_extent(self.params.trajectory, self.input.last.pos_enu), f"the {src.name}")
        if why is not None:
            return False, why
        self._start(src, now_s)
        return True, f"started {src.name}"

    # --- inputs -----------------------------------------------------------------------------
    def on_pose(self, pose: PoseIn, rx_s: float, now_s: float, superseded: bool = False) -> Command | None:
        """A pose received at ``rx_s`` (receive clock) when the ROS clock read ``now_s`` (``superseded``: a
        newer one was already in the queue)."""
        self.input.source_latched = self.state is not FlightState.DISARMED   # auto: decided while disarmed
        st = self.input.on_pose(pose, rx_s, now_s, superseded)
        return None if st is None else self._on_state(st, now_s)

    def on_twist(self, twist: TwistIn, rx_s: float, now_s: float, superseded: bool = False) -> Command | None:
        self.input.source_latched = self.state is not FlightState.DISARMED
        st = self.input.on_twist(twist, rx_s, now_s, superseded)
        return None if st is None else self._on_state(st, now_s)

    def on_vehicle_state(self, vs: VehicleState, now_s: float, rx_s: float | None = None) -> Command | None:
        """The bridge's view of the vehicle: kept for the interlocks; a new kill, or a stage that
        reports disarmed while airborne, makes the controller agree (EMERGENCY, motors off)."""
        self.vehicle = vs
        if self.compensated is not None and self.params.tracking.predictor.use_measured_link_latency:
            if not self.set_link_latency(vs.link_latency_s):     # out of range: the configured value, counted
                self.refused_link_latencies += 1
                self.set_link_latency(None)
        new_kill, self._vehicle_killed = vs.killed and not self._vehicle_killed, vs.killed
        sup = self.supervisor
        if sup.state in (FlightState.DISARMED, FlightState.EMERGENCY):
            return None
        if new_kill or (vs.killed and sup.state in AIRBORNE):
            sup.safety_stop(now_s, "the bridge's ~/kill stopped the motors")
        elif (self.params.safety.require_vehicle_link and sup.state in AIRBORNE and vs.stage_armed is False
              and not vs.arm_ack_pending):
            sup.safety_stop(now_s, f"the vehicle's stage reports disarmed (stage state {vs.stage_state})")
        else:
            return None
        stamp = self.command_stamp_s(now_s if rx_s is None else rx_s, now_s)
        return self._zero(stamp, "off", sent_s=stamp)

    def tick(self, rx_s: float, now_s: float | None = None) -> Command | None:
        """Watchdog at receive time ``rx_s`` (ROS clock ``now_s``, transitions are logged on it): the
        failsafe command to publish now (stamped ``command_stamp_s``), or None while poses flow."""
        now_s = rx_s if now_s is None else now_s
        before = self.state
        fs = self.supervisor.watchdog(now_s, self.mocap_age_s(rx_s), self._last_z())
        stamp = self.command_stamp_s(rx_s, now_s)
        if fs is Failsafe.LEVEL_HOLD:
            g = self.params.gains
            return self._emit(stamp, g.mass_kg * g.gravity_mps2, ZERO, "failsafe_level", sent_s=stamp)
        if fs is Failsafe.DESCEND:
            g = self.params.gains
            return self._emit(stamp, g.mass_kg * (g.gravity_mps2 - self.params.supervisor.descent_accel_mps2),
                              ZERO, "failsafe_descend", sent_s=stamp)
        if before is not self.state:      # disarmed by the watchdog: say so to the motors at once
            return self._zero(stamp, "off", sent_s=stamp)
        return None

    # --- the loop ---------------------------------------------------------------------------
    def _on_state(self, st: MocapState, now_s: float) -> Command:
        sup = self.supervisor
        fs_before = sup.failsafe
        sup.watchdog(now_s, self.mocap_age_s(st.rx_s), st.pos_enu[2])
        if fs_before is not Failsafe.NONE and sup.failsafe is Failsafe.NONE and sup.state in AIRBORNE:
            # Back from a failsafe (it lasted less than motors_off_after_s): fly on toward the active
            # reference (a take-off keeps climbing to its height, a waypoint stays the target), with
            # the SOSM restarted (t0, σ = 0). Holding "where it is found" instead turned a 0.15 s
            # mocap stall during take-off into a vehicle that declared FLYING at 0.25 m (HIL test).
            self._reset_law()
        sp = None
        if sup.state is FlightState.ARMED or sup.state in AIRBORNE:
            t_now = st.t_s - self._source_t0
            if sup.state in AIRBORNE:
                sp, sp_t, sp_id = self._source.at(t_now), t_now, self._source_id
            why = self.crash.update(st.stamp_s, st.vel_enu, st.q_enu_flu, st.omega_flu,
                                    sp is not None and not sp.position_control)
            if why is None and sup.state in AIRBORNE:
                why = self._fence_and_takeoff(st)
            if why is not None:
                sup.safety_stop(now_s, why)
        if sup.state not in AIRBORNE:
            return self._zero(st.stamp_s, "idle" if sup.state is FlightState.ARMED else "off")

        dt = st.dt_s
        if dt > self.params.input.max_sample_gap_s:
            self._reset_law()
            dt = 0.0
        # tracking mode: the reference at the instant the command takes effect (0 without the predictor)
        ahead = self.compensated.lookahead_s(dt) if self.compensated is not None else 0.0
        t_ref = st.t_s + ahead - self._source_t0
        # Without a lookahead this is the instant the safety checks above evaluated: the setpoint sources
        # are pure functions of time, so theirs is reused (issue 14: one reference evaluation a pose) unless
        # the checks started another source (hold, landing) or the instant differs in any bit.
        if not (sp is not None and sp_id == self._source_id and t_ref == sp_t
                and math.copysign(1.0, t_ref) == math.copysign(1.0, sp_t)):
            sp = self._source.at(t_ref)
        if sup.state is FlightState.TAKING_OFF and sp.done:
            tol = self.params.supervisor.takeoff_tolerance_m
            if abs(st.pos_enu[2] - sp.pos_enu[2]) < tol:
                sup.takeoff_complete(now_s)
                src = make_builtin(self.params.trajectory, st.pos_enu)
                self._start(src if src is not None else Hold(sp.pos_enu), st.t_s)
                sp = self._source.at(0.0)
        elif sup.state is FlightState.LANDING:
            p = self.params.supervisor
            still = math.sqrt(sum(v * v for v in st.vel_enu)) < p.landed_speed_mps
            # Touchdown: no descent with thrust below the hover thrust measured in flight, and the descending
            # reference already below the vehicle: what holds it up is the ground (also a ground higher than
            # configured); or, as before, low above the configured ground after the ramp (paper mode with a
            # lighter vehicle than its model settles there above the ground, eq. 44 having no integral).
            touchdown = still and (
                (self._last_thrust_n < self.params.safety.touchdown_thrust_fraction * self.hover_thrust_n
                 and st.pos_enu[2] - sp.pos_enu[2] > p.landed_height_m)
                or (sp.done and st.pos_enu[2] - p.ground_height_m < p.landed_height_m))
            if sup.update_landing(st.t_s, touchdown):
                return self._zero(st.stamp_s, "off")
        self.last_setpoint = sp

        segment = self._source_id * 1000 + sp.segment
        if self.tracker is not None:
            g = self.params.gains
            att = None if sp.position_control else AttitudeTarget(
                frames.q_enu_flu_from_q_ia(sp.q_id), frames.vec_flu_from_a(sp.omega_d_a), g.mass_kg * g.gravity_mps2)
            w = self.compensated.step(State(st.pos_enu, st.vel_enu, st.q_enu_flu, st.omega_flu),
                                      Target(FlatPoint(sp.pos_enu, sp.vel_enu, sp.acc_enu, sp.jerk_enu,
                                                       snap_enu=sp.snap_enu), att, segment), dt, st.stamp_s)
            out, thrust, torque = self.tracker.last, w.thrust_n, w.torque_flu
        else:
            meas = Measurement(frames.vec_i_from_enu(st.pos_enu), frames.vec_i_from_enu(st.vel_enu),
                               frames.q_ia_from_q_enu_flu(st.q_enu_flu), frames.vec_a_from_flu(st.omega_flu))
            ref = Reference(frames.vec_i_from_enu(sp.pos_enu), sp.q_id, sp.omega_d_a, sp.position_control, segment)
            out = self.sosm.step(meas, ref, dt)
            thrust, torque = out.thrust_n, frames.vec_flu_from_a(out.torque_a)
        if not (math.isfinite(thrust) and all(math.isfinite(v) for v in torque)):
            self.non_finite_outputs += 1
            sup.emergency_stop(now_s, "non-finite command computed")
            return self._zero(st.stamp_s, "off")
        cmd = self._emit(st.stamp_s, thrust, torque, "control", out, sp.pos_enu)
        if sup.state is FlightState.FLYING:      # the hover thrust the touchdown rule compares with
            self.hover_thrust_n += (cmd.thrust_n - self.hover_thrust_n) * (
                1.0 - math.exp(-dt / self.params.safety.hover_thrust_tau_s))
        return cmd

    def _fence_and_takeoff(self, st: MocapState) -> str | None:
        """Geofence stages and the take-off abort, airborne; returns a reason to stop the motors, and
        otherwise applies the hold or the landing itself."""
        sup, p = self.supervisor, self.params.safety
        stage, where = self.fence.stage(st.pos_enu)
        if stage == FENCE_OFF:
            return f"fence: {where}: motors off"
        if stage == FENCE_LAND and sup.state in (FlightState.TAKING_OFF, FlightState.FLYING):
            sup.fence_land(st.t_s, f"fence: {where}: landing")
            self._start_landing(st)
        elif stage == FENCE_SOFT and self._fence_armed and sup.state in (FlightState.TAKING_OFF, FlightState.FLYING):
            hold = self.fence.clamp(st.pos_enu)
            self._fence_armed = False
            sup.fence_hold(st.t_s, f"fence: {where}: holding at the boundary "
                           f"({hold[0]:.2f}, {hold[1]:.2f}, {hold[2]:.2f})")
            self._start(Hold(hold), st.t_s)
        elif not self._fence_armed and self.fence.depth_inside(st.pos_enu) >= p.fence_rearm_m:
            self._fence_armed = True
        if sup.state is FlightState.TAKING_OFF and self._takeoff_from is not None:
            t0, z0 = self._takeoff_from
            self._takeoff_rise_m = max(self._takeoff_rise_m, st.pos_enu[2] - z0)
            rise_min = self.params.supervisor.landed_height_m
            if st.t_s - t0 >= p.takeoff_abort_s and self._takeoff_rise_m < rise_min:
                sup.abort_takeoff(st.t_s, f"take-off aborted: risen {self._takeoff_rise_m:.3f} m (less than "
                                  f"{rise_min} m) {st.t_s - t0:.2f} s after the take-off began: motors off")
        return None

    def _reset_law(self) -> None:
        """Activation (t0 of eq. 15, σ = 0); in tracking mode also the position integral and the
        short-way sign (docs/tracking-mode.md: when σ is reset)."""
        if self.tracker is not None:
            self.tracker.reset()
        else:
            self.sosm.reset()

    def _sent(self, stamp_s: float, sent_s: float | None, thrust: float, torque: Vec3) -> None:
        """Every command into the predictor's history; one answering a pose leaves the controller the
        motion capture's latency after the pose's capture (its stamp), a watchdog one at ``sent_s``."""
        if self.compensated is not None:
            if sent_s is None:
                sent_s = stamp_s + self.params.tracking.predictor.mocap_latency_s
            self.compensated.record(thrust, torque, sent_s)

    def _emit(self, stamp_s: float, thrust: float, torque: Vec3, source: str, out: Output | None = None,
              ref_pos: Vec3 | None = None, sent_s: float | None = None) -> Command:
        p = self.params.supervisor
        t = min(p.thrust_max_n, max(p.thrust_min_n, thrust))
        l0, l1, l2 = p.torque_max_nm
        v0, v1, v2 = torque               # unrolled (issue 14): the same min/max per axis
        tq = (min(l0, max(-l0, v0)), min(l1, max(-l1, v1)), min(l2, max(-l2, v2)))
        sat = t != thrust or tq != (v0, v1, v2)
        self.saturated += sat
        if source == "control":
            self._last_thrust_n = t
        self.commands += 1
        self._sent(stamp_s, sent_s, t, tq)
        return Command(stamp_s, t, tq, source, self.state, self.supervisor.failsafe, out, ref_pos, sat)

    def _zero(self, stamp_s: float, source: str, sent_s: float | None = None) -> Command:
        self.commands += 1
        self._sent(stamp_s, sent_s, 0.0, ZERO)
        return Command(stamp_s, 0.0, ZERO, source, self.state, self.supervisor.failsafe)
