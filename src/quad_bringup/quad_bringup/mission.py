"""The standard mission, as a pure state machine shared by the offline loop and ``quadfly fly``:
arm, take off, hover, waypoints, a slow circle, land, disarm; with per-phase tracking figures.

The mission knows its own references (what it asked for), so the tracking error is measured
against them, independently of what the controller reports.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quad_common.config import Validated, param
from quad_sosm_control.setpoints import Circle

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class MissionParams(Validated):
    takeoff_height_m: float = param("height the controller takes off to (its supervisor.takeoff_height_m)", "m",
                                    lo=0.1)
    hover_s: float = param("hover after take-off", "s", lo=0.0)
    waypoints_enu_m: tuple[float, ...] = param("waypoints x1, y1, z1, ... in world ENU", "m")
    waypoint_hold_s: float = param("time at each waypoint", "s", lo=0.0, lo_open=True)
    circle_center_enu_m: Vec3 = param("centre of the slow circle", "m")
    circle_radius_m: float = param("radius of the slow circle", "m", lo=0.0, lo_open=True)
    circle_period_s: float = param("period of the slow circle at full speed", "s", lo=0.0, lo_open=True)
    circle_revolutions: float = param("revolutions of the circle", "", lo=0.0, lo_open=True)
    circle_sample_hz: float = param("rate of the points of the command_trajectory sent for the circle", "Hz",
                                    lo=1.0, hi=200.0)
    transfer_hold_s: float = param("time to fly to the circle's start point", "s", lo=0.0, lo_open=True)
    step_timeout_s: float = param("take-off and landing must complete within this", "s", lo=0.0, lo_open=True)
    settled_tolerance_m: float = param("a waypoint counts as reached within this at the end of its hold", "m",
                                       lo=0.0, lo_open=True)

    def _validate(self) -> None:
        if not self.waypoints_enu_m or len(self.waypoints_enu_m) % 3:
            self._fail("waypoints_enu_m", "must hold x, y, z for at least one waypoint")

    @property
    def waypoints(self) -> list[Vec3]:
        w = self.waypoints_enu_m
        return [tuple(w[i:i + 3]) for i in range(0, len(w), 3)]

    def circle(self) -> Circle:
        return Circle(self.circle_center_enu_m, self.circle_radius_m, self.circle_period_s, self.circle_revolutions)


@dataclass
class Phase:
    name: str
    start_s: float
    end_s: float = math.inf
    ref: object = None          # callable t_since_start -> pos_enu, or None (no tracking figure)
    samples: list = field(default_factory=list)   # (t, err_m)


@dataclass(frozen=True)
class Action:
    kind: str                   # arm | takeoff | pose | trajectory | land | disarm
    pos_enu: Vec3 | None = None
    times_s: tuple = ()
    points_enu: tuple = ()
    vels_enu: tuple = ()
    accs_enu: tuple = ()


class Mission:
    """Call ``step(now, state, truth_pos, mocap_ok)`` regularly; it returns the actions to carry out now and
    ``done``/``failed`` when the mission is over. ``result(ok, reason)`` reports a refused action."""

    def __init__(self, p: MissionParams):
        self.p = p
        self.phases: list[Phase] = []
        self.done = False
        self.failed: str | None = None
        self._stage = "arm"
        self._t_stage = None
        self._wp = 0
        self._takeoff_xy: tuple[float, float] | None = None
        self.log: list[tuple[float, str]] = []

    def _begin(self, name: str, now: float, ref=None) -> None:
        if self.phases and math.isinf(self.phases[-1].end_s):
            self.phases[-1].end_s = now
        self.phases.append(Phase(name, now, ref=ref))
        self.log.append((now, name))

    def result(self, action: Action, ok: bool, reason: str) -> None:
        if not ok and self.failed is None:
            self.failed = f"{action.kind} refused: {reason}"

    def step(self, now: float, state: str, pos_enu: Vec3, mocap_ok: bool = True) -> list[Action]:
        """``state``: the controller's flight state; ``pos_enu``: ground truth; ``mocap_ok``: motion
        capture reaches the controller (the mission arms only then)."""
        if self.done or self.failed:
            return []
        p = self.p
        ph = self.phases[-1] if self.phases else None
        if ph is not None and ph.ref is not None:
            ref = ph.ref(now - ph.start_s)
            ph.samples.append((now, math.dist(ref, pos_enu)))
        st = self._stage
        if st == "arm":
            if self._t_stage is None:
                self._t_stage = now
            if not mocap_ok:
                return self._timeout(now, "waiting for motion capture")
            self._stage, self._t_stage = "armed", now
            self._begin("arm", now)
            return [Action("arm")]
        if st == "armed":
            if state == "ARMED":
                self._stage, self._t_stage = "takeoff", now
                self._takeoff_xy = (pos_enu[0], pos_enu[1])
                self._begin("takeoff", now)
                return [Action("takeoff")]
            return self._timeout(now, "arming")
        if st == "takeoff":
            if state == "FLYING":
                hover = (self._takeoff_xy[0], self._takeoff_xy[1], p.takeoff_height_m)
                self._stage, self._t_stage = "hover", now
                self._begin("hover", now, ref=lambda t, h=hover: h)
                return []
            return self._timeout(now, "take-off")
        if st == "hover":
            if now - self._t_stage >= p.hover_s:
                return self._next_waypoint(now)
            return []
        if st == "waypoint":
            if now - self._t_stage >= p.waypoint_hold_s:
                return self._next_waypoint(now)
            return []
        if st == "transfer":
            if now - self._t_stage >= p.transfer_hold_s:
                c = p.circle()
                n = int(math.ceil(c.duration_s * p.circle_sample_hz)) + 1
                ts = [min(i / p.circle_sample_hz, c.duration_s) for i in range(n)]
                sps = [c.at(t) for t in ts]
                self._stage, self._t_stage = "circle", now
                self._begin("circle", now, ref=lambda t, c=c: c.at(t).pos_enu)
                return [Action("trajectory", times_s=tuple(ts), points_enu=tuple(s.pos_enu for s in sps),
                               vels_enu=tuple(s.vel_enu for s in sps), accs_enu=tuple(s.acc_enu for s in sps))]
            return []
        if st == "circle":
            if now - self._t_stage >= p.circle().duration_s:
                self._stage, self._t_stage = "land", now
                self._begin("land", now)
                return [Action("land")]
            return []
        if st == "land":
            if state == "DISARMED":
                self._stage = "finished"
                self._begin("disarmed", now)
                self.phases[-1].end_s = now
                self.done = True
                return [Action("disarm")]
            return self._timeout(now, "landing")
        return []

    def _next_waypoint(self, now: float) -> list[Action]:
        wps = self.p.waypoints
        if self._wp < len(wps):
            w = wps[self._wp]
            self._wp += 1
            self._stage, self._t_stage = "waypoint", now
            self._begin(f"waypoint_{self._wp}", now, ref=lambda t, w=w: w)
            return [Action("pose", pos_enu=w)]
        start = self.p.circle().at(0.0).pos_enu
        self._stage, self._t_stage = "transfer", now
        self._begin("to_circle", now, ref=lambda t, s=start: s)
        return [Action("pose", pos_enu=start)]

    def _timeout(self, now: float, what: str) -> list[Action]:
        if now - self._t_stage > self.p.step_timeout_s:
            self.failed = f"{what} did not complete within {self.p.step_timeout_s} s"
        return []

    def summary(self) -> dict:
        """Per phase: duration, RMS and max position error against the mission's own reference, and
        the error at the end of the phase (what a settled waypoint shows)."""
        phases = []
        for ph in self.phases:
            d = {"name": ph.name, "start_s": ph.start_s, "duration_s": ph.end_s - ph.start_s}
            if ph.samples:
                e = np.array([s[1] for s in ph.samples])
                d.update(rms_m=float(np.sqrt(np.mean(e ** 2))), max_m=float(e.max()), final_m=float(e[-1]))
                if ph.name.startswith("waypoint") or ph.name == "to_circle":
                    d["reached"] = bool(e[-1] < self.p.settled_tolerance_m)
            phases.append(d)
        total = (self.phases[-1].end_s - self.phases[0].start_s) if self.phases else 0.0
        return {"result": "success" if self.done and not self.failed else "failed",
                "reason": self.failed or "", "duration_s": total, "phases": phases}
