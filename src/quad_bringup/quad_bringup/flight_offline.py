"""The ROS flight, without ROS: ``Simulator`` and ``FlightCore`` wired directly, with the same
message-shaped inputs the nodes exchange (mocap samples in, body wrench out), the motion-capture
latency, the watchdog timer and, optionally, a radio between controller and vehicle (``radio.Link``). Deterministic; used by tests, margin checks and benchmarks, and as
the reference the DDS flight is compared with."""
from __future__ import annotations

import math
from dataclasses import dataclass, field


from quad_sim_node.simulator import SimParams, Simulator
from quad_sosm_control.flight_core import ControllerParams, FlightCore
from quad_sosm_control.mocap_input import PoseIn, TwistIn
from quad_sosm_control.setpoints import Sampled

from .mission import Mission, MissionParams
from .radio import Link, Radio


@dataclass
class FlightLog:
    t_s: list = field(default_factory=list)
    pos_enu: list = field(default_factory=list)
    q_enu_flu: list = field(default_factory=list)
    ref_enu: list = field(default_factory=list)
    thrust_n: list = field(default_factory=list)
    torque_flu: list = field(default_factory=list)
    state: list = field(default_factory=list)
    motor_n: list = field(default_factory=list)


def pose_twist(sample, frame_id: str) -> tuple[PoseIn, TwistIn]:
    """The messages the driver publishes for a sample, with its stamps (sim clock)."""
    return (PoseIn(sample.pose_stamp_s, frame_id, sample.pos_w, sample.q_wb),
            TwistIn(sample.twist_stamp_s, frame_id, sample.vel_w, sample.omega))


class OfflineFlight:
    def __init__(self, sim_params: SimParams, ctrl_params: ControllerParams, frame_id: str = "world",
                 link: Link | None = None, seed: int = 1):
        self.sim = Simulator(sim_params)
        self.core = FlightCore(ctrl_params)
        self.frame_id = frame_id
        self.log = FlightLog()
        self._next_tick = 0.0
        self.radio = Radio(link, seed) if link is not None else None

    def _deliver(self) -> None:
        """Commands whose arrival falls within the coming plant step act from its start."""
        if self.radio is not None:
            for thrust, torque in self.radio.arrived(self.sim.t_s + self.sim.params.plant_dt_s):
                self.sim.set_wrench(thrust, torque)

    def _apply(self, cmd) -> None:
        if cmd is not None:
            if self.radio is None:
                self.sim.set_wrench(cmd.thrust_n, cmd.torque_flu)
            else:
                self.radio.send(self.sim.t_s, (cmd.thrust_n, cmd.torque_flu))
                self._deliver()
            lg = self.log
            lg.t_s.append(self.sim.t_s)
            lg.pos_enu.append(self.sim.state.pos_w)
            lg.q_enu_flu.append(self.sim.state.q_wb)
            lg.ref_enu.append(cmd.ref_pos_enu if cmd.ref_pos_enu is not None else (math.nan,) * 3)
            lg.thrust_n.append(cmd.thrust_n)
            lg.torque_flu.append(cmd.torque_flu)
            lg.state.append(cmd.state.value)
            lg.motor_n.append(tuple(self.sim.motors.thrust_n))

    def run_until(self, t_end_s: float, on_step=None) -> None:
        """Advance to ``t_end_s``: mocap samples are delivered as they are released (pose, then twist),
        each answered by the controller at once (received, on the simulated clock, at the instant the
        driver publishes it); the watchdog ticks at its period."""
        period = self.core.params.watchdog_period_s
        while self.sim.t_s < t_end_s - 1e-9:
            self._deliver()
            limit = min(t_end_s, self._next_tick, self.radio.next_arrival_s if self.radio is not None else math.inf)
            twists = self.sim.params.mocap.stream_velocity
            for s in self.sim.advance_to_next_event(limit):
                pose, twist = pose_twist(s, self.frame_id)
                now = self.sim.t_s
                self._apply(self.core.on_pose(pose, now, now))
                if twists:
                    self._apply(self.core.on_twist(twist, now, now))
            if self.sim.t_s >= self._next_tick - 1e-9:
                self._apply(self.core.tick(self.sim.t_s))
                self._next_tick += period
                if on_step is not None:
                    on_step(self)

    def fly_mission(self, mp: MissionParams, timeout_s: float = 300.0, fault=None) -> Mission:
        """``fault(flight, mission)``: called at every mission step (tests inject faults)."""
        mission = Mission(mp)

        def on_step(f: "OfflineFlight") -> None:
            now = f.sim.t_s
            if fault is not None:
                fault(f, mission)
            for a in mission.step(now, f.core.state.value, f.sim.state.pos_w, f.core.mocap_age_s(now) < 0.1,
                                  q_enu_flu=f.sim.state.q_wb):
                mission.result(a, *self.execute(a, now))
        while not (mission.done or mission.failed) and self.sim.t_s < timeout_s:
            self.run_until(self.sim.t_s + 0.1, on_step)
        if not mission.done and not mission.failed:
            mission.failed = f"mission not finished after {timeout_s} s"
        return mission

    def execute(self, a, now: float) -> tuple[bool, str]:
        c = self.core
        if a.kind == "arm":
            return c.arm(now)
        if a.kind == "takeoff":
            return c.takeoff(now)
        if a.kind == "pose":
            return c.set_pose_setpoint(a.pos_enu, now)
        if a.kind == "trajectory":
            return c.set_trajectory(Sampled(list(a.times_s), list(a.points_enu), list(a.vels_enu),
                                            list(a.accs_enu) or None), now, now)
        if a.kind == "land":
            return c.land(now)
        if a.kind == "disarm":
            return c.disarm(now)
        if a.kind == "emergency_stop":
            res, cmd = c.emergency_stop(now)
            self._apply(cmd)
            return res
        raise ValueError(a.kind)
