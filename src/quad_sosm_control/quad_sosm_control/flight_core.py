"""Everything the controller node does, without ROS: mocap input -> supervisor -> reference ->
SOSM (paper frames) -> limited body wrench (FLU). The node only converts messages and publishes.

Time: ``now_s`` and stamps are on the node's clock (ROS time, or /clock in simulation).
The controller computes once per accepted pose (event-driven), with the measured sample interval;
``tick`` is the watchdog, called from a timer, which produces the failsafe commands when the
poses stop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quad_common.config import Validated, param
from quad_common.stamps import stamp_to_s

from . import frames
from .gains import SosmGains
from .mocap_input import MocapInput, MocapInputParams, MocapState, PoseIn, TwistIn
from .quaternion import Vec3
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
    trajectory: TrajectoryParams
    watchdog_period_s: float = param("period of the motion-capture watchdog timer", "s", lo=0.001, hi=0.5)
    diagnostics_period_s: float = param("period of /diagnostics", "s", lo=0.05, hi=60.0)
    publish_internal_signals: bool = param("publish S_q, σ, q_e, τ_a, τ_p and the reference for plots")


@dataclass(frozen=True, slots=True)
class Command:
    """What the node publishes on command_wrench (body FLU)."""

    stamp_s: float           # stamp of the pose it was computed from; ``now`` for watchdog commands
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

    # --- parameters -------------------------------------------------------------------------
    def set_params(self, params: ControllerParams) -> None:
        """Swap the parameter set between two steps; the controller's state is kept."""
        self.params = params
        self.input.params = params.input
        self.supervisor.params = params.supervisor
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

    def mocap_age_s(self, now_s: float) -> float:
        last = self.input.last
        return math.inf if last is None else max(0.0, now_s - last.stamp_s)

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
    def arm(self, now_s: float) -> tuple[bool, str]:
        return self.supervisor.request_arm(now_s, self.mocap_age_s(now_s), self._last_z())

    def disarm(self, now_s: float) -> tuple[bool, str]:
        return self.supervisor.request_disarm(now_s)

    def takeoff(self, now_s: float) -> tuple[bool, str]:
        ok, why = self.supervisor.request_takeoff(now_s, self.mocap_age_s(now_s))
        if ok:
            p = self.params.supervisor
            x, y, z = self.input.last.pos_enu
            target = (x, y, p.ground_height_m + p.takeoff_height_m)
            self._start(takeoff_landing(self.params.trajectory, (x, y, z), target, p.takeoff_speed_mps),
                        self.input.last.stamp_s)
            self._reset_law()   # activation: t0 of eq. 15, σ = 0
        return ok, why

    def land(self, now_s: float) -> tuple[bool, str]:
        ok, why = self.supervisor.request_land(now_s)
        if ok:
            p = self.params.supervisor
            x, y, z = self.input.last.pos_enu
            self._start(takeoff_landing(self.params.trajectory, (x, y, z),
                                        (x, y, p.ground_height_m - p.landing_target_below_m), p.landing_speed_mps),
                        self.input.last.stamp_s)
        return ok, why

    def emergency_stop(self, now_s: float) -> tuple[tuple[bool, str], Command]:
        res = self.supervisor.emergency_stop(now_s)
        return res, self._zero(now_s, "off", sent_s=now_s)

    def set_pose_setpoint(self, pos_enu: Vec3, now_s: float) -> tuple[bool, str]:
        if self.state is not FlightState.FLYING:
            self.refused_setpoints += 1
            return False, f"{self.state.value}: setpoints are taken in FLYING"
        if not all(math.isfinite(v) for v in pos_enu):
            self.refused_setpoints += 1
            return False, "non-finite setpoint"
        here = self.last_setpoint.pos_enu if self.last_setpoint is not None else self.input.last.pos_enu
        self._start(pose_setpoint(self.params.trajectory, here, tuple(pos_enu)), now_s)
        return True, "ok"

    def set_trajectory(self, traj: Sampled, start_s: float, now_s: float) -> tuple[bool, str]:
        if self.state is not FlightState.FLYING:
            self.refused_setpoints += 1
            return False, f"{self.state.value}: trajectories are taken in FLYING"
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
        self._start(src, now_s)
        return True, f"started {src.name}"

    # --- inputs -----------------------------------------------------------------------------
    def on_pose(self, pose: PoseIn, now_s: float) -> Command | None:
        st = self.input.on_pose(pose)
        return None if st is None else self._on_state(st, now_s)

    def on_twist(self, twist: TwistIn, now_s: float) -> Command | None:
        st = self.input.on_twist(twist)
        return None if st is None else self._on_state(st, now_s)

    def tick(self, now_s: float) -> Command | None:
        """Watchdog: the failsafe command to publish now, or None while poses flow."""
        before = self.state
        fs = self.supervisor.watchdog(now_s, self.mocap_age_s(now_s), self._last_z())
        if fs is Failsafe.LEVEL_HOLD:
            g = self.params.gains
            return self._emit(now_s, g.mass_kg * g.gravity_mps2, ZERO, "failsafe_level", sent_s=now_s)
        if fs is Failsafe.DESCEND:
            g = self.params.gains
            return self._emit(now_s, g.mass_kg * (g.gravity_mps2 - self.params.supervisor.descent_accel_mps2),
                              ZERO, "failsafe_descend", sent_s=now_s)
        if before is not self.state:      # disarmed by the watchdog: say so to the motors at once
            return self._zero(now_s, "off", sent_s=now_s)
        return None

    # --- the loop ---------------------------------------------------------------------------
    def _on_state(self, st: MocapState, now_s: float) -> Command:
        sup = self.supervisor
        fs_before = sup.failsafe
        sup.watchdog(now_s, self.mocap_age_s(now_s), st.pos_enu[2])
        if fs_before is not Failsafe.NONE and sup.failsafe is Failsafe.NONE and sup.state in AIRBORNE:
            # Back from a failsafe (it lasted less than motors_off_after_s): fly on toward the active
            # reference (a take-off keeps climbing to its height, a waypoint stays the target), with
            # the SOSM restarted (t0, σ = 0). Holding "where it is found" instead turned a 0.15 s
            # mocap stall during take-off into a vehicle that declared FLYING at 0.25 m (HIL test).
            self._reset_law()
        if sup.state not in AIRBORNE:
            return self._zero(st.stamp_s, "idle" if sup.state is FlightState.ARMED else "off")

        dt = st.dt_s
        if dt > self.params.input.max_sample_gap_s:
            self._reset_law()
            dt = 0.0
        # tracking mode: the reference at the instant the command takes effect (0 without the predictor)
        ahead = self.compensated.lookahead_s(dt) if self.compensated is not None else 0.0
        sp = self._source.at(st.stamp_s + ahead - self._source_t0)
        if sup.state is FlightState.TAKING_OFF and sp.done:
            tol = self.params.supervisor.takeoff_tolerance_m
            if abs(st.pos_enu[2] - sp.pos_enu[2]) < tol:
                sup.takeoff_complete(st.stamp_s)
                src = make_builtin(self.params.trajectory, st.pos_enu)
                self._start(src if src is not None else Hold(sp.pos_enu), st.stamp_s)
                sp = self._source.at(0.0)
        elif sup.state is FlightState.LANDING:
            speed = math.sqrt(sum(v * v for v in st.vel_enu))
            if sup.update_landing(st.stamp_s, st.pos_enu[2], speed, sp.done):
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
            sup.emergency_stop(st.stamp_s, "non-finite command computed")
            return self._zero(st.stamp_s, "off")
        return self._emit(st.stamp_s, thrust, torque, "control", out, sp.pos_enu)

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
        lim = p.torque_max_nm
        tq = tuple(min(m, max(-m, v)) for v, m in zip(torque, lim))
        sat = t != thrust or tq != tuple(torque)
        self.saturated += sat
        self.commands += 1
        self._sent(stamp_s, sent_s, t, tq)
        return Command(stamp_s, t, tq, source, self.state, self.supervisor.failsafe, out, ref_pos, sat)

    def _zero(self, stamp_s: float, source: str, sent_s: float | None = None) -> Command:
        self.commands += 1
        self._sent(stamp_s, sent_s, 0.0, ZERO)
        return Command(stamp_s, 0.0, ZERO, source, self.state, self.supervisor.failsafe)
