"""Flight supervisor: who may fly, and what happens when motion capture goes quiet.

States::

    DISARMED --arm--> ARMED --takeoff--> TAKING_OFF --(height reached)--> FLYING --land--> LANDING
       ^                |                                                                   |
       +----disarm------+<---------------(landed: touchdown detected for landed_hold_s)-----+
    any --emergency_stop--> EMERGENCY --disarm--> DISARMED

Arming and take-off are refused while any interlock row fails (``safety.interlocks``: fresh mocap,
inside the arena, on the ground, z up, upright, the vehicle link, the battery; take-off also needs the
stage to have acknowledged ARM); the refusal names every failing row. The safety layer's verdicts
(``safety.py``) arrive here as transitions with their reason:

    fence_hold   soft boundary crossed: the state stays (TAKING_OFF becomes FLYING), the flight core
                 holds at the boundary
    fence_land   hard boundary crossed: LANDING
    safety_stop  crash, impact, the motors-off fence, the bridge's kill: EMERGENCY (motors off)
    abort_takeoff  the vehicle did not leave the ground: DISARMED (motors off)
    update_landing touchdown detected for landed_hold_s: DISARMED

Motion-capture watchdog, while airborne (TAKING_OFF, FLYING, LANDING), on the age of the last
accepted sample:

    age > level_after_s      LEVEL_HOLD  zero torque, thrust m g (no attitude is measured: the
                                         best the vehicle can do is keep its attitude and not climb)
    age > descend_after_s    DESCEND     zero torque, thrust m (g - a_descent): sink slowly
    age > motors_off_after_s MOTORS_OFF  motors off, state DISARMED (latched until re-armed)

and straight to MOTORS_OFF beyond the first limit when the last known height was on the ground.
Fresh samples during LEVEL_HOLD/DESCEND end the failsafe: the flight continues toward the
active reference, with the SOSM restarted. In ARMED (on the ground, idling) mocap older than
descend_after_s disarms: a scheduling hiccup of 0.1 s on a loaded ground station while the stage
acknowledges ARM is no reason to disarm, and take-off needs fresh mocap anyway.
Every transition has a reason, kept for logs and /diagnostics.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from quad_common.config import Validated, param

from .safety import Check, age_text, refusal


class FlightState(enum.Enum):
    DISARMED = "DISARMED"
    ARMED = "ARMED"
    TAKING_OFF = "TAKING_OFF"
    FLYING = "FLYING"
    LANDING = "LANDING"
    EMERGENCY = "EMERGENCY"


AIRBORNE = (FlightState.TAKING_OFF, FlightState.FLYING, FlightState.LANDING)


class Failsafe(enum.Enum):
    NONE = "NONE"
    LEVEL_HOLD = "LEVEL_HOLD"
    DESCEND = "DESCEND"
    MOTORS_OFF = "MOTORS_OFF"


@dataclass(frozen=True)
class SupervisorParams(Validated):
    arm_mocap_max_age_s: float = param("arming and take-off need a motion-capture sample this fresh", "s",
                                       lo=0.0, lo_open=True, hi=3600.0)
    ground_height_m: float = param("height of the ground in world ENU", "m", lo=-1000.0, hi=1000.0)
    takeoff_height_m: float = param("take-off height above the ground", "m", lo=0.1, hi=1000.0)
    takeoff_speed_mps: float = param("climb rate of the take-off reference", "m/s", lo=0.0, lo_open=True, hi=340.0)
    takeoff_tolerance_m: float = param("take-off is complete within this distance of the target", "m",
                                       lo=0.0, lo_open=True, hi=1000.0)
    landing_speed_mps: float = param("sink rate of the landing reference", "m/s", lo=0.0, lo_open=True, hi=340.0)
    landing_target_below_m: float = param("the landing reference ends this far below the ground, so "
                                          "that the thrust settles below the weight", "m", lo=0.0, hi=1000.0)
    landed_height_m: float = param("on the ground: within this of the ground height (arming, the watchdog); "
                                   "left the ground: this far above the take-off point", "m", lo=0.0, lo_open=True,
                                   hi=1000.0)
    landed_speed_mps: float = param("touchdown: speed below this (no descent)...", "m/s", lo=0.0, lo_open=True,
                                    hi=340.0)
    landed_hold_s: float = param("...for this long (with safety.touchdown_thrust_fraction)", "s", lo=0.0, hi=3600.0)
    level_after_s: float = param("mocap older than this: LEVEL_HOLD", "s", lo=0.0, lo_open=True, hi=3600.0)
    descend_after_s: float = param("mocap older than this: DESCEND", "s", lo=0.0, lo_open=True, hi=3600.0)
    motors_off_after_s: float = param("mocap older than this: motors off", "s", lo=0.0, lo_open=True, hi=3600.0)
    descent_accel_mps2: float = param("DESCEND thrust is m (g - this)", "m/s²", lo=0.0, hi=1000.0)
    thrust_min_n: float = param("published thrust is clipped to [thrust_min_n, thrust_max_n] in flight", "N",
                                lo=0.0, hi=1000.0)
    thrust_max_n: float = param("upper clip of the published thrust", "N", lo=0.0, lo_open=True, hi=1000.0)
    torque_max_nm: tuple[float, float, float] = param("published torque is clipped per axis (FLU) to ±this",
                                                      "N·m", lo=0.0, lo_open=True, hi=100.0)

    def _validate(self) -> None:
        if not self.level_after_s < self.descend_after_s < self.motors_off_after_s:
            self._fail("descend_after_s", f"the watchdog limits must increase: level_after_s "
                       f"{self.level_after_s} < descend_after_s < motors_off_after_s {self.motors_off_after_s}")
        if self.thrust_min_n >= self.thrust_max_n:
            self._fail("thrust_min_n", f"must be below thrust_max_n = {self.thrust_max_n}")


@dataclass(frozen=True, slots=True)
class Transition:
    t_s: float
    old: str
    new: str
    reason: str


class Supervisor:
    """The state machine alone: decisions from requests, mocap age and the vehicle's height/speed."""

    def __init__(self, params: SupervisorParams):
        self.params = params
        self.state = FlightState.DISARMED
        self.failsafe = Failsafe.NONE
        self.transitions: list[Transition] = []
        self._landed_since: float | None = None

    def _go(self, t_s: float, state: FlightState | None = None, failsafe: Failsafe | None = None,
            reason: str = "") -> None:
        old = f"{self.state.value}/{self.failsafe.value}"
        if state is not None:
            self.state = state
        if failsafe is not None:
            self.failsafe = failsafe
        self.transitions.append(Transition(t_s, old, f"{self.state.value}/{self.failsafe.value}", reason))

    _age_text = staticmethod(age_text)

    def height_above_ground(self, z_enu: float) -> float:
        return z_enu - self.params.ground_height_m

    # --- requests: (accepted, reason) -------------------------------------------------------
    def request_arm(self, t_s: float, checks: list[Check]) -> tuple[bool, str]:
        """``checks``: the arming interlocks (``safety.interlocks``), every one must pass."""
        if self.state is FlightState.EMERGENCY:
            return False, "in EMERGENCY: disarm first"
        if self.state is not FlightState.DISARMED:
            return False, f"already {self.state.value}"
        why = refusal(checks)
        if why is not None:
            return False, why
        self._go(t_s, FlightState.ARMED, Failsafe.NONE, "arm requested")
        return True, "armed"

    def request_disarm(self, t_s: float) -> tuple[bool, str]:
        if self.state in AIRBORNE:
            return False, f"{self.state.value}: in the air, use land or emergency_stop"
        if self.state is FlightState.DISARMED:
            return True, "already disarmed"
        self._go(t_s, FlightState.DISARMED, Failsafe.NONE, "disarm requested")
        return True, "disarmed"

    def request_takeoff(self, t_s: float, checks: list[Check]) -> tuple[bool, str]:
        """``checks``: the take-off interlocks (``safety.interlocks(..., takeoff=True)``)."""
        if self.state is not FlightState.ARMED:
            return False, f"{self.state.value}: take-off needs ARMED"
        why = refusal(checks)
        if why is not None:
            return False, why
        self._go(t_s, FlightState.TAKING_OFF, reason="takeoff requested")
        return True, "taking off"

    def request_land(self, t_s: float) -> tuple[bool, str]:
        if self.state not in (FlightState.TAKING_OFF, FlightState.FLYING):
            return False, f"{self.state.value}: nothing to land"
        self._go(t_s, FlightState.LANDING, reason="land requested")
        return True, "landing"

    def emergency_stop(self, t_s: float, reason: str = "emergency_stop requested") -> tuple[bool, str]:
        if self.state is not FlightState.EMERGENCY:
            self._go(t_s, FlightState.EMERGENCY, Failsafe.NONE, reason)
        return True, "motors off"

    # --- progress -----------------------------------------------------------------------------
    def takeoff_complete(self, t_s: float) -> None:
        if self.state is FlightState.TAKING_OFF:
            self._go(t_s, FlightState.FLYING, reason="take-off height reached")

    def update_landing(self, t_s: float, touchdown: bool) -> bool:
        """In LANDING: True (and DISARMED) once ``touchdown`` has held for landed_hold_s."""
        if self.state is not FlightState.LANDING or not touchdown:
            self._landed_since = None
            return False
        if self._landed_since is None:
            self._landed_since = t_s
        if t_s - self._landed_since >= self.params.landed_hold_s:
            self._go(t_s, FlightState.DISARMED, Failsafe.NONE, "landed: touchdown detected")
            self._landed_since = None
            return True
        return False

    # --- the safety layer's verdicts ----------------------------------------------------------------
    def fence_hold(self, t_s: float, reason: str) -> None:
        """Soft boundary: the flight goes on (a take-off ends there), holding at the boundary."""
        self._go(t_s, FlightState.FLYING if self.state is FlightState.TAKING_OFF else None, reason=reason)

    def fence_land(self, t_s: float, reason: str) -> None:
        if self.state in (FlightState.TAKING_OFF, FlightState.FLYING):
            self._go(t_s, FlightState.LANDING, reason=reason)

    def safety_stop(self, t_s: float, reason: str) -> None:
        """Motors off at once: EMERGENCY (disarm to leave it)."""
        self.emergency_stop(t_s, reason)

    def abort_takeoff(self, t_s: float, reason: str) -> None:
        if self.state is FlightState.TAKING_OFF:
            self._go(t_s, FlightState.DISARMED, Failsafe.NONE, reason)

    def watchdog(self, t_s: float, mocap_age_s: float, last_z_enu: float | None) -> Failsafe:
        """Update the failsafe stage from the age of the last accepted mocap sample."""
        p = self.params
        if self.state is FlightState.ARMED and mocap_age_s > p.descend_after_s:
            self._go(t_s, FlightState.DISARMED, Failsafe.NONE, f"disarmed: {self._age_text(mocap_age_s)}")
            return self.failsafe
        if self.state not in AIRBORNE:
            return self.failsafe
        on_ground = last_z_enu is not None and self.height_above_ground(last_z_enu) < p.landed_height_m
        if mocap_age_s > p.motors_off_after_s or (mocap_age_s > p.level_after_s and on_ground):
            why = "on the ground" if mocap_age_s <= p.motors_off_after_s else f"beyond {p.motors_off_after_s} s"
            self._go(t_s, FlightState.DISARMED, Failsafe.MOTORS_OFF,
                     f"failsafe motors off ({why}): {self._age_text(mocap_age_s)}")
            return self.failsafe
        if mocap_age_s > p.descend_after_s:
            if self.failsafe is not Failsafe.DESCEND:
                self._go(t_s, failsafe=Failsafe.DESCEND, reason=f"failsafe descend: {self._age_text(mocap_age_s)}")
        elif mocap_age_s > p.level_after_s:
            if self.failsafe is not Failsafe.LEVEL_HOLD:
                self._go(t_s, failsafe=Failsafe.LEVEL_HOLD, reason=f"failsafe level and hold: {self._age_text(mocap_age_s)}")
        elif self.failsafe is not Failsafe.NONE:
            self._go(t_s, failsafe=Failsafe.NONE, reason="motion capture back")
        return self.failsafe
