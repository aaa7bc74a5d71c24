"""The standard mission, as a pure state machine shared by the offline loop and ``quadfly fly``:
arm, take off, hover, waypoints, a slow circle, land, disarm; with per-phase tracking figures.

The mission knows its own references (what it asked for), so the tracking error is measured
against them, independently of what the controller reports: each ground-truth sample against the
reference at that sample's own time (a sample that arrives late is not compared with a reference that
has moved on).

Success is earned, phase by phase (``criterion`` of each phase in the summary):

    arm        the controller went ARMED
    takeoff    it reached the take-off height (FLYING)
    hover      tracked: largest error within hover_tolerance_m
    waypoint_k reached: error at the end of the hold within settled_tolerance_m (also to_circle)
    circle     tracked: largest error within circle_tolerance_m
    land       landed: DISARMED after LANDING, within settled_tolerance_m of the take-off height
    disarmed   the controller is DISARMED at the end

and no crash: a tilt beyond crash_tilt_deg, the controller in EMERGENCY, or motors off (DISARMED)
while airborne ends the mission at once (with an emergency_stop when the controller still flies).
``summary()`` lists every criterion that failed.

Time base: the mission is stepped with the clock of the flight (simulated in lockstep, ROS time in real
time); the summary gives every time in seconds after the arm request (``t0_s`` on that clock), which is
the time base of ``quadfly fly``'s table and figures too.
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
                                    lo=0.1, hi=1000.0)
    hover_s: float = param("hover after take-off", "s", lo=0.0, hi=3600.0)
    waypoints_enu_m: tuple[float, ...] = param("waypoints x1, y1, z1, ... in world ENU", "m", lo=-1000.0, hi=1000.0)
    waypoint_hold_s: float = param("time at each waypoint", "s", lo=0.0, lo_open=True, hi=3600.0)
    circle_center_enu_m: Vec3 = param("centre of the slow circle", "m", lo=-1000.0, hi=1000.0)
    circle_radius_m: float = param("radius of the slow circle", "m", lo=0.0, lo_open=True, hi=1000.0)
    circle_period_s: float = param("period of the slow circle at full speed", "s", lo=0.0, lo_open=True, hi=3600.0)
    circle_revolutions: float = param("revolutions of the circle", "", lo=0.0, lo_open=True, hi=1000.0)
    circle_sample_hz: float = param("rate of the points of the command_trajectory sent for the circle", "Hz",
                                    lo=1.0, hi=200.0)
    transfer_hold_s: float = param("time to fly to the circle's start point", "s", lo=0.0, lo_open=True, hi=3600.0)
    step_timeout_s: float = param("take-off and landing must complete within this", "s", lo=0.0, lo_open=True, hi=3600.0)
    settled_tolerance_m: float = param("a waypoint counts as reached within this at the end of its hold", "m",
                                       lo=0.0, lo_open=True, hi=1000.0)
    hover_tolerance_m: float = param("hover counts as tracked when its largest error stays within this", "m",
                                     lo=0.0, lo_open=True, hi=5.0)
    circle_tolerance_m: float = param("the circle counts as tracked when its largest error stays within this",
                                      "m", lo=0.0, lo_open=True, hi=5.0)
    crash_tilt_deg: float = param("a tilt (ground truth) beyond this is a crash: the mission ends", "deg",
                                  lo=10.0, hi=180.0)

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
    outcome: tuple[bool, str] | None = None      # (ok, detail) of a criterion judged when the phase ended


# What each phase must achieve (summary "criterion").
CRITERIA = {"arm": "armed", "takeoff": "reached the take-off height", "hover": "tracked",
            "to_circle": "reached", "circle": "tracked", "land": "landed", "disarmed": "disarmed"}


def tilt_deg(q_enu_flu) -> float:
    """Angle between the body z axis and the world z axis [deg], from q (w, x, y, z) ENU <- FLU."""
    w, x, y, z = q_enu_flu
    n = w * w + x * x + y * y + z * z
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y) / n))))


@dataclass(frozen=True)
class Action:
    kind: str                   # arm | takeoff | pose | trajectory | land | disarm | emergency_stop
    pos_enu: Vec3 | None = None
    times_s: tuple = ()
    points_enu: tuple = ()
    vels_enu: tuple = ()
    accs_enu: tuple = ()


# Stages in which the vehicle is in the air: motors off there is a crash.
_AIRBORNE_STAGES = ("hover", "waypoint", "transfer", "circle")


class Mission:
    """Call ``step(now, state, truth_pos, ...)`` regularly; it returns the actions to carry out now and
    ``done``/``failed`` when the mission is over. ``result(ok, reason)`` reports a refused action."""

    def __init__(self, p: MissionParams):
        self.p = p
        self.phases: list[Phase] = []
        self.done = False
        self.failed: str | None = None
        self.crash: dict | None = None          # {"t_s", "phase", "reason"} (t_s on the mission's clock)
        self._stage = "arm"
        self._t_stage = None
        self._wp = 0
        self._takeoff_pos: Vec3 | None = None
        self._last_sample_t = -math.inf
        self._seen_landing = False
        self._now = -math.inf                   # the last step's time: where an unfinished phase ends
        self.log: list[tuple[float, str]] = []

    def _begin(self, name: str, now: float, ref=None) -> None:
        if self.phases and math.isinf(self.phases[-1].end_s):
            self.phases[-1].end_s = now
        self.phases.append(Phase(name, now, ref=ref))
        self.log.append((now, name))

    def result(self, action: Action, ok: bool, reason: str) -> None:
        if not ok and self.failed is None:
            self.failed = f"{action.kind} refused: {reason}"

    def _crashed(self, state: str, q_enu_flu) -> str | None:
        if state == "EMERGENCY":
            return "the controller is in EMERGENCY"
        if self._stage in _AIRBORNE_STAGES and state == "DISARMED":
            return "motors off in the air (the controller went DISARMED)"
        if q_enu_flu is not None and self._stage not in ("arm", "armed"):
            tilt = tilt_deg(q_enu_flu)
            if tilt > self.p.crash_tilt_deg:
                return f"tilt {tilt:.0f}° > {self.p.crash_tilt_deg:g}°"
        return None

    def step(self, now: float, state: str, pos_enu: Vec3, mocap_ok: bool = True, link_ok: bool = True,
             stage_armed: bool = True, q_enu_flu=None, truth_t: float | None = None) -> list[Action]:
        """``state``: the controller's flight state; ``pos_enu``, ``q_enu_flu``: ground truth, sampled at
        ``truth_t`` (default ``now``); ``mocap_ok``: motion capture reaches the controller (the mission
        arms only then); ``link_ok``: the vehicle's stage beats (the controller refuses to arm before);
        ``stage_armed``: the stage has acknowledged ARM (the controller refuses a take-off before). Both
        always true without a bridge."""
        if self.done or self.failed:
            return []
        self._now = now
        p = self.p
        ph = self.phases[-1] if self.phases else None
        t_truth = now if truth_t is None else truth_t
        if ph is not None and ph.ref is not None and ph.start_s <= t_truth and t_truth > self._last_sample_t:
            ph.samples.append((t_truth, math.dist(ph.ref(t_truth - ph.start_s), pos_enu)))
            self._last_sample_t = t_truth
        why = self._crashed(state, q_enu_flu)
        if why is not None:
            name = ph.name if ph is not None else "arm"
            self.crash = {"t_s": now, "phase": name, "reason": why}
            self.failed = f"crash in {name}: {why}"
            return [] if state in ("EMERGENCY", "DISARMED") else [Action("emergency_stop")]
        st = self._stage
        if st == "arm":
            if self._t_stage is None:
                self._t_stage = now
            if not mocap_ok or not link_ok:
                return self._timeout(now, "waiting for motion capture" if not mocap_ok else "waiting for the vehicle link")
            self._stage, self._t_stage = "armed", now
            self._begin("arm", now)
            return [Action("arm")]
        if st == "armed":
            if state == "ARMED" and stage_armed:
                self._stage, self._t_stage = "takeoff", now
                self._takeoff_pos = tuple(pos_enu)
                self._begin("takeoff", now)
                return [Action("takeoff")]
            return self._timeout(now, "arming")
        if st == "takeoff":
            if state == "FLYING":
                hover = (self._takeoff_pos[0], self._takeoff_pos[1], p.takeoff_height_m)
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
            if state == "LANDING":
                self._seen_landing = True
            if state == "DISARMED":
                dz = pos_enu[2] - self._takeoff_pos[2]
                ok = self._seen_landing and abs(dz) <= p.settled_tolerance_m
                ph.outcome = (ok, f"DISARMED {dz:+.3f} m from the take-off height"
                              + ("" if self._seen_landing else ", never seen LANDING"))
                self._stage = "finished"
                self._begin("disarmed", now)
                self.phases[-1].outcome = (state == "DISARMED", state)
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

    def expected_phases(self) -> list[str]:
        """Every phase of a complete mission, in order."""
        wps = [f"waypoint_{k + 1}" for k in range(len(self.p.waypoints))]
        return ["arm", "takeoff", "hover", *wps, "to_circle", "circle", "land", "disarmed"]

    def _judge(self, ph: Phase, last: bool, e: np.ndarray | None) -> tuple[str, bool, str]:
        """(criterion, ok, detail) of one flown phase."""
        p = self.p
        name = ph.name
        crit = CRITERIA.get(name, "reached")
        if last and not self.done:
            return crit, False, "did not complete"
        if name in ("hover", "circle"):
            tol = p.hover_tolerance_m if name == "hover" else p.circle_tolerance_m
            if e is None or not len(e):
                return crit, False, "no ground truth"
            ok = bool(e.max() <= tol)
            return crit, ok, f"largest error {e.max():.3f} m {'<=' if ok else '>'} {tol:g} m"
        if name.startswith("waypoint") or name == "to_circle":
            if e is None or not len(e):
                return crit, False, "no ground truth"
            ok = bool(e[-1] < p.settled_tolerance_m)
            return crit, ok, f"error at the end of the hold {e[-1]:.3f} m {'<' if ok else '>='} " \
                             f"{p.settled_tolerance_m:g} m"
        if ph.outcome is not None:
            return crit, ph.outcome[0], ph.outcome[1]
        return crit, True, ""      # arm, takeoff: the next phase began only once they were met

    def summary(self) -> dict:
        """Per phase: start (seconds after the arm request), duration, RMS and max position error
        against the mission's own reference, the error at the end of the phase (what a settled waypoint
        shows), and its criterion; ``failed`` lists every criterion not met (phases not flown, a crash,
        the reason the mission stopped). ``result`` is success only when that list is empty; ``reason``
        is why the mission stopped, else the criteria that failed."""
        t0 = self.phases[0].start_s if self.phases else None
        phases, failed = [], []
        for i, ph in enumerate(self.phases):
            end = ph.end_s if math.isfinite(ph.end_s) else max(ph.start_s, self._now)
            d = {"name": ph.name, "start_s": ph.start_s - t0, "duration_s": end - ph.start_s}
            e = np.array([x[1] for x in ph.samples]) if ph.samples else None
            if e is not None:
                d.update(rms_m=float(np.sqrt(np.mean(e ** 2))), max_m=float(e.max()), final_m=float(e[-1]))
                if ph.name.startswith("waypoint") or ph.name == "to_circle":
                    d["reached"] = bool(e[-1] < self.p.settled_tolerance_m)
            crit, ok, detail = self._judge(ph, i == len(self.phases) - 1, e)
            d.update(criterion=crit, ok=ok, detail=detail)
            if not ok:
                failed.append({"phase": ph.name, "criterion": crit, "detail": detail})
            phases.append(d)
        flown = {ph.name for ph in self.phases}
        missing = [n for n in self.expected_phases() if n not in flown]
        if missing:
            failed.append({"phase": missing[0], "criterion": "flown", "detail": f"not flown: {', '.join(missing)}"})
        crash = None
        if self.crash is not None:
            crash = dict(self.crash, t_s=self.crash["t_s"] - (t0 if t0 is not None else self.crash["t_s"]))
            failed.insert(0, {"phase": crash["phase"], "criterion": "no crash",
                              "detail": f"crash at t = {crash['t_s']:.2f} s: {crash['reason']}"})
        elif self.failed:
            failed.insert(0, {"phase": self.phases[-1].name if self.phases else "arm", "criterion": "completed",
                              "detail": self.failed})
        total = (phases[-1]["start_s"] + phases[-1]["duration_s"]) if phases else 0.0
        ok = self.done and not failed
        return {"result": "success" if ok else "failed",
                "reason": self.failed or "; ".join(f"{f['phase']}: {f['criterion']}: {f['detail']}" for f in failed),
                "failed": failed, "crash": crash, "t0_s": t0, "duration_s": total, "phases": phases}
