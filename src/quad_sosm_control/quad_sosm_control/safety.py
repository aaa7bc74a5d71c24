"""The controller's safety layer, without ROS: geofence, crash detection, arming and take-off
interlocks, and the vehicle's health as the bridge reports it (``vehicle_state``). World ENU, body
FLU, SI units. The supervisor turns the verdicts into transitions with their reasons; the flight
core applies them (docs/design.md, "Safety layer", has the reasons for each rule).

* ``interlocks(...)``: every arming/take-off check as ``Check(name, ok, detail)`` rows, the same rows a
  preflight report prints; arming and take-off are refused while any row fails, naming it.
* ``Fence``: a box in the world (the soft boundary) and two margins beyond it. Setpoints and
  trajectories outside the soft box are refused; a vehicle that crosses it holds at the boundary;
  beyond the first margin it lands; beyond the second the motors stop.
* ``CrashDetector``: tilt beyond a limit for a time, a body rate beyond a limit for a time, a vehicle
  tilted beyond the arming tolerance that does not move (lying on its side: no hovering vehicle is
  still while tilted), or an impact (a deceleration no thrust can produce, from a speed a landing
  never has): motors off. Tilt, rate and the lying rule are suspended while a reference commands the
  attitude itself (the paper's loop) and ``safety.acrobatics`` is on, and for
  ``acrobatics_recovery_s`` after.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

from quad_common.config import Validated, param

from . import quaternion as qt
from .quaternion import Quat, Vec3


@dataclass(frozen=True)
class SafetyParams(Validated):
    """Limits of the safety layer (params-file section ``safety``)."""

    require_vehicle_link: bool = param("arming and take-off need the bridge's vehicle_state (stage heartbeat, "
                                       "ARM acknowledged): true for a real vehicle and HIL, false for a simulator "
                                       "flown without a bridge")
    require_preflight: bool = param("arming needs the bringup's acknowledgement that its preflight report passed "
                                    "(~/preflight_passed, taken only while every arming interlock passes): true in a "
                                    "real flight (quadfly flight --real sets it), false for a bench or a simulator")
    vehicle_state_max_age_s: float = param("a vehicle_state older than this counts as absent", "s", lo=0.05, hi=10.0)
    stage_heartbeat_max_age_s: float = param("the stage's heartbeat counts as present when younger than this "
                                             "(it beats at 1 Hz)", "s", lo=0.1, hi=30.0)
    battery_min_v: float = param("arming and take-off need at least this battery voltage when the stage "
                                 "reports one", "V", lo=0.0, hi=60.0)
    arena_min_enu_m: Vec3 = param("soft geofence: lower corner of the arena box, world ENU", "m",
                                  lo=-1000.0, hi=1000.0)
    arena_max_enu_m: Vec3 = param("soft geofence: upper corner of the arena box, world ENU", "m",
                                  lo=-1000.0, hi=1000.0)
    fence_land_margin_m: float = param("hard geofence: this far beyond the soft box, land", "m", lo=0.01, hi=10.0)
    fence_off_margin_m: float = param("this far beyond the soft box, motors off", "m", lo=0.02, hi=20.0)
    fence_rearm_m: float = param("after a soft-boundary hold, the next crossing counts once the vehicle has been "
                                 "this far inside again (noise at the boundary is not a new crossing)", "m",
                                 lo=0.0, hi=1.0)
    arm_tilt_max_rad: float = param("arming and take-off need the vehicle upright within this tilt", "rad",
                                    lo=0.01, hi=0.8)
    takeoff_abort_s: float = param("take-off is aborted (motors off) when the vehicle has not risen "
                                   "supervisor.landed_height_m above its start point this long after the "
                                   "take-off began", "s", lo=0.1, hi=30.0)
    touchdown_thrust_fraction: float = param("touchdown: commanded thrust below this fraction of the hover thrust "
                                             "measured in flight, no descent (speed below "
                                             "supervisor.landed_speed_mps) and the landing reference below the "
                                             "vehicle, for supervisor.landed_hold_s", "", lo=0.1, hi=1.0)
    hover_thrust_tau_s: float = param("the hover thrust is the commanded thrust in FLYING, filtered with this time "
                                      "constant", "s", lo=0.1, hi=60.0)
    crash_tilt_max_rad: float = param("crash: tilt beyond this...", "rad", lo=0.1, hi=3.1)
    crash_tilt_hold_s: float = param("...for longer than this", "s", lo=0.0, hi=5.0)
    crash_rate_max_rps: float = param("crash: body rate (norm) beyond this...", "rad/s", lo=0.5, hi=100.0)
    crash_rate_hold_s: float = param("...for longer than this", "s", lo=0.0, hi=5.0)
    crash_lying_hold_s: float = param("crash: tilted beyond arm_tilt_max_rad and slower than "
                                      "supervisor.landed_speed_mps for longer than this (lying on its side: a "
                                      "hovering vehicle tilted 15° accelerates at 0.27 g)", "s", lo=0.05, hi=30.0)
    impact_decel_mps2: float = param("impact: a deceleration beyond this, over...", "m/s²", lo=5.0, hi=10000.0)
    impact_window_s: float = param("...the velocity change since the newest sample at least this old (one sample "
                                   "apart, mocap noise would trip it at high rates)...", "s", lo=0.001, hi=0.5)
    impact_speed_min_mps: float = param("...from a speed of at least this", "m/s", lo=0.05, hi=50.0)
    acrobatics: bool = param("accept references that command the attitude itself (trajectory.type paper_loop); "
                             "the tilt, rate and lying limits are suspended while they do")
    acrobatics_recovery_s: float = param("the suspension lasts this long after such a reference stops "
                                         "commanding the attitude (the vehicle levels out)", "s", lo=0.0, hi=10.0)

    def _validate(self) -> None:
        for i, axis in enumerate("xyz"):
            if self.arena_min_enu_m[i] >= self.arena_max_enu_m[i]:
                self._fail("arena_min_enu_m", f"{axis} must be below arena_max_enu_m {self.arena_max_enu_m}")
        if self.fence_off_margin_m <= self.fence_land_margin_m:
            self._fail("fence_off_margin_m", f"must be beyond fence_land_margin_m = {self.fence_land_margin_m}")
        if self.fence_rearm_m >= self.fence_land_margin_m:
            self._fail("fence_rearm_m", f"must be below fence_land_margin_m = {self.fence_land_margin_m}")
        if self.crash_tilt_max_rad <= self.arm_tilt_max_rad:
            self._fail("crash_tilt_max_rad", f"must be above arm_tilt_max_rad = {self.arm_tilt_max_rad}")


# --- the vehicle as the bridge sees it ----------------------------------------------------------------
VEHICLE_STATE_KEYS = ("stamp_s", "heartbeat_age_s", "stage_armed", "stage_state", "arm_ack_pending",
                      "battery_v", "link_latency_s", "killed")


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The bridge's ``vehicle_state`` (std_msgs/String, one JSON object). Times on the bridge's clock,
    which is the controller's (both run on the ground station, or both on /clock)."""

    stamp_s: float
    heartbeat_age_s: float | None      # None: no stage heartbeat received yet
    stage_armed: bool | None           # from the stage's HEARTBEAT; None before the first
    stage_state: str | None            # the stage firmware's state (DISARMED, ACTIVE, RAMP, FAILSAFE, KILLED, ...),
                                       # else the MAV_STATE of its HEARTBEAT (STANDBY, ACTIVE, CRITICAL, ...)
    arm_ack_pending: bool              # an ARM/DISARM sent and not yet acknowledged
    battery_v: float | None            # None: the stage does not report it
    link_latency_s: float | None       # None: not measured
    killed: bool                       # the bridge's ~/kill latch

    @classmethod
    def from_json(cls, text: str) -> "VehicleState":
        """Raises ValueError naming the key and the value that are wrong (non-finite numbers included)."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"vehicle_state is not JSON ({e})") from None
        if not isinstance(d, dict):
            raise ValueError(f"vehicle_state is not a JSON object: {text[:80]!r}")
        missing = [k for k in VEHICLE_STATE_KEYS if k not in d]
        if missing:
            raise ValueError(f"vehicle_state lacks {', '.join(missing)}")

        def num(k: str, optional: bool) -> float | None:
            v = d[k]
            if v is None and optional:
                return None
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"vehicle_state {k} = {v!r}: must be a finite number{' or null' if optional else ''}")
            return float(v)

        def flag(k: str, optional: bool) -> bool | None:
            v = d[k]
            if (v is None and optional) or isinstance(v, bool):
                return v
            raise ValueError(f"vehicle_state {k} = {v!r}: must be true or false{' or null' if optional else ''}")
        state = d["stage_state"]
        if state is not None and not isinstance(state, str):
            raise ValueError(f"vehicle_state stage_state = {state!r}: must be a string or null")
        return cls(num("stamp_s", False), num("heartbeat_age_s", True), flag("stage_armed", True), state,
                   flag("arm_ack_pending", False), num("battery_v", True), num("link_latency_s", True),
                   flag("killed", False))


# --- interlocks ---------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Check:
    """One row of the interlocks / preflight report."""

    name: str
    ok: bool
    detail: str


ARM_CHECKS = ("mocap_fresh", "inside_arena", "on_ground", "z_up", "upright", "vehicle_state", "stage_heartbeat",
              "battery")
TAKEOFF_CHECKS = ARM_CHECKS + ("stage_armed", "not_killed")


def age_text(age_s: float) -> str:
    return "no motion capture received yet" if math.isinf(age_s) else f"no motion capture for {age_s:.2f} s"


def body_z_in_world(q_enu_flu: Quat) -> Vec3:
    return qt.rotate(q_enu_flu, (0.0, 0.0, 1.0))


def interlocks(p: SafetyParams, ground_height_m: float, landed_height_m: float, mocap_max_age_s: float,
               now_s: float, pos_enu: Vec3 | None, q_enu_flu: Quat | None, mocap_age_s: float,
               vehicle: VehicleState | None, takeoff: bool) -> list[Check]:
    """Every check arming needs (``ARM_CHECKS``), and with ``takeoff`` those of take-off as well
    (``TAKEOFF_CHECKS``), in that order, each with what it saw. Pure: a preflight report calls it too."""
    rows = [Check("mocap_fresh", mocap_age_s <= mocap_max_age_s,
                  f"sample {mocap_age_s:.3f} s old (limit {mocap_max_age_s} s)" if mocap_age_s <= mocap_max_age_s
                  else age_text(mocap_age_s))]
    if pos_enu is None or q_enu_flu is None:
        rows += [Check(n, False, "no motion capture") for n in ("inside_arena", "on_ground", "z_up", "upright")]
    else:
        out = Fence(p).outside(pos_enu, 0.0)
        rows.append(Check("inside_arena", out is None, "inside the arena box" if out is None else out))
        h = pos_enu[2] - ground_height_m
        rows.append(Check("on_ground", abs(h) <= landed_height_m,
                          f"height {h:.3f} m above the ground (tolerance ±{landed_height_m} m)"))
        bz = body_z_in_world(q_enu_flu)
        axis = max(range(3), key=lambda i: abs(bz[i]))
        up = axis == 2 and bz[2] > 0.0
        rows.append(Check("z_up", up, "the body z axis points along world +z" if up else
                          f"the body z axis points along world {'-' if bz[axis] < 0 else '+'}{'xyz'[axis]} "
                          f"({bz[0]:.2f}, {bz[1]:.2f}, {bz[2]:.2f}): upside down, or a motion-capture world that "
                          f"is not z-up (a Y-up server: stream Z-up, REP 103)"))
        tilt = qt.tilt_rad(q_enu_flu)
        rows.append(Check("upright", tilt <= p.arm_tilt_max_rad,
                          f"tilt {math.degrees(tilt):.1f}° (limit {math.degrees(p.arm_tilt_max_rad):.1f}°)"))
    fresh = vehicle is not None and now_s - vehicle.stamp_s <= p.vehicle_state_max_age_s

    def link(names: tuple[str, ...], evaluate) -> list[Check]:
        """The rows that need the vehicle link: not required, unknown, or ``evaluate(vehicle)``."""
        if not p.require_vehicle_link:
            return [Check(n, True, "not required (safety.require_vehicle_link false)") for n in names]
        if vehicle is None:
            return [Check(n, False, "no vehicle_state from the bridge received") for n in names]
        return evaluate(vehicle)

    def heartbeat(v: VehicleState) -> list[Check]:
        age = now_s - v.stamp_s
        rows = [Check("vehicle_state", fresh, f"from the bridge {age:.2f} s ago (limit {p.vehicle_state_max_age_s} s)")]
        if v.heartbeat_age_s is None:
            return rows + [Check("stage_heartbeat", False, "no heartbeat from the vehicle's stage yet")]
        hb = v.heartbeat_age_s + max(0.0, age)
        return rows + [Check("stage_heartbeat", fresh and hb <= p.stage_heartbeat_max_age_s,
                             f"last stage heartbeat {hb:.2f} s ago (limit {p.stage_heartbeat_max_age_s} s)")]

    def armed(v: VehicleState) -> list[Check]:
        ok = bool(v.stage_armed) and not v.arm_ack_pending and fresh
        return [Check("stage_armed", ok, "the stage has acknowledged ARM and reports armed" if ok else
                      f"stage armed {v.stage_armed}, ARM acknowledgement "
                      f"{'pending' if v.arm_ack_pending else 'not pending'}: wait for the stage"),
                Check("not_killed", not v.killed, "the bridge's kill latch is released" if not v.killed
                      else "the bridge is killed: disarm, then arm again")]
    rows += link(("vehicle_state", "stage_heartbeat"), heartbeat)
    if vehicle is None or vehicle.battery_v is None:
        rows.append(Check("battery", True, "not reported by the stage"))
    else:
        rows.append(Check("battery", vehicle.battery_v >= p.battery_min_v,
                          f"{vehicle.battery_v:.2f} V (minimum {p.battery_min_v} V)"))
    if takeoff:
        rows += link(("stage_armed", "not_killed"), armed)
    return rows


def preflight_row(p: SafetyParams, passed_s: float | None) -> Check:
    """The arming row of the bringup's acknowledgement (``safety.require_preflight``)."""
    if not p.require_preflight:
        return Check("preflight", True, "not required (safety.require_preflight false)")
    if passed_s is None:
        return Check("preflight", False, "the preflight report has not passed (quadfly flight --real acknowledges "
                                         "it through ~/preflight_passed)")
    return Check("preflight", True, f"the preflight report passed at t = {passed_s:.3f} s")


def refusal(rows: list[Check]) -> str | None:
    """The reason a request is refused (every failing check, named), or None when all pass."""
    bad = [f"{c.name}: {c.detail}" for c in rows if not c.ok]
    return "; ".join(bad) if bad else None


# --- geofence -----------------------------------------------------------------------------------------
FENCE_OK, FENCE_SOFT, FENCE_LAND, FENCE_OFF = 0, 1, 2, 3


class Fence:
    """The arena box (soft boundary) and the two margins beyond it."""

    def __init__(self, p: SafetyParams):
        self.lo, self.hi = p.arena_min_enu_m, p.arena_max_enu_m
        self.land_margin_m, self.off_margin_m = p.fence_land_margin_m, p.fence_off_margin_m
        # The box inside all three of stage()'s (the bounds outside() compares with, the same expressions):
        # a position within it is FENCE_OK without the per-axis loops (issue 14: every pose is checked)
        ms = (self.off_margin_m, self.land_margin_m, 0.0)
        self._ok_lo = tuple(max(self.lo[i] - m for m in ms) for i in range(3))
        self._ok_hi = tuple(min(self.hi[i] + m for m in ms) for i in range(3))

    def outside(self, pos_enu: Vec3, margin_m: float) -> str | None:
        """None when ``pos_enu`` is inside the box grown by ``margin_m``, else which bound it is beyond."""
        for i, axis in enumerate("xyz"):
            v = pos_enu[i]
            if v < self.lo[i] - margin_m:
                return f"{axis} = {v:.3f} m below the arena's {self.lo[i] - margin_m:.3f} m"
            if v > self.hi[i] + margin_m:
                return f"{axis} = {v:.3f} m beyond the arena's {self.hi[i] + margin_m:.3f} m"
        return None

    def stage(self, pos_enu: Vec3) -> tuple[int, str | None]:
        """(FENCE_OK | FENCE_SOFT | FENCE_LAND | FENCE_OFF, which bound)."""
        lo, hi = self._ok_lo, self._ok_hi
        if lo[0] <= pos_enu[0] <= hi[0] and lo[1] <= pos_enu[1] <= hi[1] and lo[2] <= pos_enu[2] <= hi[2]:
            return FENCE_OK, None          # (a NaN fails these and takes the loops, as before)
        for stage, margin in ((FENCE_OFF, self.off_margin_m), (FENCE_LAND, self.land_margin_m), (FENCE_SOFT, 0.0)):
            why = self.outside(pos_enu, margin)
            if why is not None:
                return stage, why
        return FENCE_OK, None

    def depth_inside(self, pos_enu: Vec3) -> float:
        """Distance to the nearest face of the soft box (negative outside)."""
        return min(min(pos_enu[i] - self.lo[i], self.hi[i] - pos_enu[i]) for i in range(3))

    def clamp(self, pos_enu: Vec3) -> Vec3:
        """The nearest point of the soft box."""
        return tuple(min(self.hi[i], max(self.lo[i], pos_enu[i])) for i in range(3))

    def refuse(self, lo_enu: Vec3, hi_enu: Vec3, what: str) -> str | None:
        """A reference whose extent is the box [lo, hi]: why it is refused, or None."""
        why = self.outside(lo_enu, 0.0) or self.outside(hi_enu, 0.0)
        return None if why is None else f"{what} leaves the geofence: {why} (safety.arena_*_enu_m)"


# --- crash detection ----------------------------------------------------------------------------------
class CrashDetector:
    """Call ``update`` once per accepted sample while the motors may run; it returns the reason to stop
    them, or None. Timers are in the samples' time (stamps)."""

    def __init__(self, p: SafetyParams, still_speed_mps: float):
        """``still_speed_mps``: slower than this is not moving (supervisor.landed_speed_mps)."""
        self.p = p
        self.still_speed_mps = still_speed_mps
        self.reset()

    def reset(self) -> None:
        self._tilt_since: float | None = None
        self._rate_since: float | None = None
        self._lying_since: float | None = None
        self._suspended_until = -math.inf
        self._vel_history: list[tuple[float, Vec3]] = []     # (stamp, vel_enu), the last impact_window_s and one more

    @staticmethod
    def _held(since: float | None, cond: bool, t_s: float) -> float | None:
        return (t_s if since is None else since) if cond else None

    def update(self, t_s: float, vel_enu: Vec3, q_enu_flu: Quat, omega_flu: Vec3,
               attitude_commanded: bool) -> str | None:
        """``attitude_commanded``: the active reference commands the attitude (an acrobatic segment)."""
        p = self.p
        hist = self._vel_history
        if hist and t_s < hist[-1][0]:
            # The input re-anchored on stamps that went back (mocap_input.py): durations restart.
            hist.clear()
            self._tilt_since = self._rate_since = self._lying_since = None
        # Impact: a deceleration beyond what the motors can give (ControllerParams checks the limit
        # against thrust_max / m + g), from a speed above any landing's.
        hist.append((t_s, vel_enu))
        while len(hist) > 2 and t_s - hist[1][0] >= p.impact_window_s:
            del hist[0]
        t0, v_old = hist[0]
        # sum over a tuple, not a generator: the same floats in the same order into sum() (whose 3.12
        # compensated summation differs from a + b + c), without the generator (issue 14)
        v1 = math.sqrt(sum((vel_enu[0] * vel_enu[0], vel_enu[1] * vel_enu[1], vel_enu[2] * vel_enu[2])))
        if t_s - t0 >= p.impact_window_s:
            v0 = math.sqrt(sum((v_old[0] * v_old[0], v_old[1] * v_old[1], v_old[2] * v_old[2])))
            decel = math.dist(v_old, vel_enu) / (t_s - t0)
            if v0 >= p.impact_speed_min_mps and v1 < v0 and decel > p.impact_decel_mps2:
                return (f"impact: deceleration {decel:.0f} m/s² from {v0:.2f} m/s to {v1:.2f} m/s in "
                        f"{t_s - t0:.3f} s (limit {p.impact_decel_mps2} m/s² from {p.impact_speed_min_mps} m/s)")
        if attitude_commanded and p.acrobatics:
            self._suspended_until = t_s + p.acrobatics_recovery_s
        if t_s <= self._suspended_until:
            self._tilt_since = self._rate_since = self._lying_since = None
            return None
        tilt = qt.tilt_rad(q_enu_flu)
        rate = math.sqrt(sum((omega_flu[0] * omega_flu[0], omega_flu[1] * omega_flu[1], omega_flu[2] * omega_flu[2])))
        self._tilt_since = self._held(self._tilt_since, tilt > p.crash_tilt_max_rad, t_s)
        self._rate_since = self._held(self._rate_since, rate > p.crash_rate_max_rps, t_s)
        self._lying_since = self._held(self._lying_since, tilt > p.arm_tilt_max_rad and v1 < self.still_speed_mps, t_s)
        if self._tilt_since is not None and t_s - self._tilt_since > p.crash_tilt_hold_s:
            return (f"crash: tilt {math.degrees(tilt):.0f}° beyond {math.degrees(p.crash_tilt_max_rad):.0f}° for "
                    f"{t_s - self._tilt_since:.2f} s")
        if self._rate_since is not None and t_s - self._rate_since > p.crash_rate_hold_s:
            return f"crash: body rate {rate:.1f} rad/s beyond {p.crash_rate_max_rps} rad/s for {t_s - self._rate_since:.2f} s"
        if self._lying_since is not None and t_s - self._lying_since > p.crash_lying_hold_s:
            return (f"crash: tilted {math.degrees(tilt):.0f}° (beyond {math.degrees(p.arm_tilt_max_rad):.0f}°) "
                    f"without moving for {t_s - self._lying_since:.2f} s: lying on its side")
        return None
