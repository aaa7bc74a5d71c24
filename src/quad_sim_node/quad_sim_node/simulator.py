"""The simulated world: plant + motors + disturbances + motion capture, on one fixed-step clock.

Drives: a body wrench (``set_wrench``, what the controller node publishes; the vehicle's onboard
mixer turns it into motor commands) or per-motor thrust commands (``set_motor_commands``, what the
emulated PWM stage does). A command older than ``command_timeout_s`` stops the motors.

``advance_to(t)`` steps the plant in fixed steps up to t, capturing mocap samples on the way, and
returns the samples whose release time has come. ``next_event_s`` is the next release, which is
when a lockstep driver must stop and publish.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quad_common.config import param

from .disturbances import DisturbanceParams, Disturbances
from .mocap import MocapParams, MocapSample, MocapSensor
from .motors import MotorParams, MotorSet
from .rigid_body import PlantState, RigidBodyPlant
from .esc import EscCurveParams
from .pwm_stage import StageBoardParams, StageParams
from .vehicle import PlantParams, VehicleParams

from quad_bridge.bridge import LinkParams  # noqa: E402  (the link layer is shared, the physics is not)

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class SimParams(PlantParams):
    """Everything the simulator is configured with (params-file section ``quad_sim``)."""

    motors: MotorParams
    mocap: MocapParams
    disturbances: DisturbanceParams
    command_timeout_s: float = param("a command older than this stops the motors", "s", lo=0.0, lo_open=True, hi=3600.0)
    start_pos_enu_m: Vec3 = param("initial position, on the ground (z = 0)", "m", lo=-1000.0, hi=1000.0)
    start_yaw_rad: float = param("initial yaw (ENU, about z up)", "rad", lo=-6.2832, hi=6.2832)

    def _validate(self) -> None:
        if self.start_pos_enu_m[2] != 0.0:
            self._fail("start_pos_enu_m", "the vehicle starts on the ground: z must be 0")


class Simulator:
    def __init__(self, params: SimParams, state: PlantState | None = None):
        self.params = params
        self.plant = RigidBodyPlant(params.vehicle, params.plant_dt_s,
                                    state or PlantState.at_rest(params.start_pos_enu_m, params.start_yaw_rad))
        self.motors = MotorSet(params.motors)
        self.disturbances = Disturbances(params.disturbances)
        self.mocap = MocapSensor(params.mocap)
        self._ideal = params.motors.model == "ideal"
        self._wrench = (0.0, (0.0, 0.0, 0.0))
        self._command_t = -math.inf
        self.commands_applied = 0
        self.stale_command_steps = 0

    @property
    def t_s(self) -> float:
        return self.plant.t_s

    @property
    def state(self) -> PlantState:
        return self.plant.state

    @property
    def vehicle(self) -> VehicleParams:
        return self.params.vehicle

    def set_wrench(self, thrust_n: float, torque_flu: Vec3) -> None:
        """Collective thrust [N] and body torque (FLU) [N·m], applied from now (zero-order hold)."""
        self._command_t = self.plant.t_s
        self.commands_applied += 1
        if self._ideal:
            self._wrench = (thrust_n, torque_flu)
        else:
            self.motors.set_commands(self.motors.wrench_to_motor_commands(thrust_n, torque_flu))

    def set_motor_commands(self, thrust_n: list[float]) -> None:
        """Per-motor thrust commands [N] (the onboard stage's output), applied from now."""
        self._command_t = self.plant.t_s
        self.commands_applied += 1
        self.motors.set_commands(thrust_n)

    @property
    def next_event_s(self) -> float:
        return self.mocap.next_release_s

    def advance_to(self, t_s: float) -> list[MocapSample]:
        """Step the plant to the last fixed step at or before t; return the released samples."""
        plant, mocap, dist = self.plant, self.mocap, self.disturbances
        dt = self.params.plant_dt_s
        timeout = self.params.command_timeout_s
        out: list[MocapSample] = []
        while plant.t_s + dt <= t_s + 1e-9:
            if mocap.due(plant.t_s):
                mocap.capture(plant.t_s, plant.state)
            if plant.t_s - self._command_t > timeout:
                self.stale_command_steps += 1
                self._wrench = (0.0, (0.0, 0.0, 0.0))
                self.motors.stop()
            if self._ideal:
                thrust, torque = self._wrench
            else:
                self.motors.step(dt)
                thrust, torque = self.motors.wrench()
            plant.step(thrust, torque, dist.force_w(plant.t_s), dist.torque_b(plant.t_s))
            out.extend(mocap.released(plant.t_s))
        if mocap.due(plant.t_s):
            mocap.capture(plant.t_s, plant.state)
        out.extend(mocap.released(plant.t_s))
        return out

    def advance_to_next_event(self, limit_s: float = math.inf) -> list[MocapSample]:
        """Step until at least one sample is released, or until ``limit_s``."""
        out: list[MocapSample] = []
        dt = self.params.plant_dt_s
        while not out and self.plant.t_s + dt <= limit_s + 1e-9:
            out = self.advance_to(self.plant.t_s + dt)
        return out


@dataclass(frozen=True)
class SimNodeParams(SimParams):
    """The sim node's section: the simulated world plus how it is published."""

    rigid_body: str = param("name of the simulated rigid body: /vrpn_mocap/<rigid_body>/pose and /twist")
    world_frame_id: str = param("frame_id of the motion-capture messages (vrpn_mocap: world)")
    mode: str = param("'lockstep': publish pose k, wait for the command stamped k, step on (deterministic, "
                      "faster than real time, /clock); 'realtime': step with the wall clock",
                      choices=("lockstep", "realtime"))
    lockstep_timeout_s: float = param("lockstep: wall time to wait for the command of a pose before stepping on",
                                      "s", lo=0.001, hi=60.0)
    lockstep_recorder_max_lag_s: float = param("lockstep: before each step, wait while the recorder's ~/progress is "
                                               "this far behind the simulated time (0: never wait)", "s",
                                               lo=0.0, hi=10.0)
    lockstep_recorder_timeout_s: float = param("lockstep: a recorder that has not caught up within this (wall time) "
                                               "is taken as gone (killed, or not recording /clock) and no longer "
                                               "waited for until it reports again", "s", lo=0.001, hi=600.0)
    lockstep_recorder_topic: str = param("lockstep: the recorder's progress topic (rosgraph_msgs/Clock)")
    realtime_factor: float = param("realtime mode: simulated seconds per wall second", "", lo=0.01, hi=100.0)
    odom_rate_hz: float = param("rate of the ground-truth odometry", "Hz", lo=1.0, hi=1000.0)
    actuator_input: str = param("'wrench': command_wrench drives the vehicle's mixer directly; 'mavlink': the "
                                "emulated onboard PWM stage receives the bridge's MAVLink (realtime only)",
                                choices=("wrench", "mavlink"))
    stage: StageParams
    stage_board: StageBoardParams
    esc: EscCurveParams
    stage_link: LinkParams
    allow_network_discovery: bool = param("let the sim run with DDS discovery beyond this host or on domain 0 "
                                          "(a HIL bench on several hosts of a network without a real vehicle); "
                                          "false: it refuses to start unless ROS_AUTOMATIC_DISCOVERY_RANGE is "
                                          "LOCALHOST. A domain a real flight holds is refused regardless")

    def _validate(self) -> None:
        super()._validate()
        if self.actuator_input == "mavlink" and self.mode != "realtime":
            self._fail("actuator_input", "mavlink needs mode realtime: the link runs on the wall clock")
