"""Position setpoints and trajectories in world ENU (what users and ROS topics speak), time in s.

Every source answers ``at(t)`` with a ``Setpoint``: position (and, where known, velocity and
acceleration) in ENU, plus an attitude part in the paper's frames that only the paper's loop uses.
``t`` is the time since the source started.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from quad_common.config import Validated, param

from . import quaternion as qt
from .quaternion import Quat, Vec3
from .references import PaperLoopParams, PaperLoopReference
from . import frames

ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Setpoint:
    pos_enu: Vec3                  # [m]
    vel_enu: Vec3 = ZERO           # [m/s] (eq. 38 does not use it; logged, and for tracking modes)
    acc_enu: Vec3 = ZERO           # [m/s²]
    jerk_enu: Vec3 = ZERO          # [m/s³] (tracking mode: Ω_d feed-forward)
    q_id: Quat = qt.IDENTITY       # desired attitude in the paper's frames (A_d -> I)
    omega_d_a: Vec3 = ZERO         # desired body rate, paper frame A [rad/s]
    position_control: bool = True  # False: τ_p = 0, T = m g (the paper's loop)
    segment: int = 0               # changes restart t0 of eq. 15 (within one source)
    done: bool = False             # a finite source has reached its end (and holds it)


class Hold:
    name = "hold"

    def __init__(self, pos_enu: Vec3):
        self.pos_enu = tuple(pos_enu)

    def at(self, t_s: float) -> Setpoint:
        return Setpoint(self.pos_enu, done=True)


class Ramp:
    """Straight line from a to b at constant speed (take-off, landing)."""

    name = "ramp"

    def __init__(self, a_enu: Vec3, b_enu: Vec3, speed_mps: float):
        self.a, self.b = tuple(a_enu), tuple(b_enu)
        d = math.dist(self.a, self.b)
        self.duration_s = d / speed_mps if d > 0.0 else 0.0
        self._v = tuple((bb - aa) / self.duration_s for aa, bb in zip(self.a, self.b)) if d > 0 else ZERO

    def at(self, t_s: float) -> Setpoint:
        if t_s >= self.duration_s:
            return Setpoint(self.b, done=True)
        s = t_s / self.duration_s
        return Setpoint(tuple(aa + (bb - aa) * s for aa, bb in zip(self.a, self.b)), self._v)


class Waypoints:
    """Piecewise-constant setpoints, each held ``hold_s`` (the paper's controller regulates steps)."""

    name = "waypoints"

    def __init__(self, points_enu: list[Vec3], hold_s: float):
        self.points = [tuple(p) for p in points_enu]
        self.hold_s = hold_s

    def at(self, t_s: float) -> Setpoint:
        i = min(int(t_s // self.hold_s), len(self.points) - 1)
        return Setpoint(self.points[i], segment=i, done=t_s >= self.hold_s * len(self.points))


class Circle:
    """Horizontal circle at angle 0 from centre + (r, 0, 0), counter-clockwise seen from above; the
    angular rate ramps linearly from 0 over the first period; ``climb_mps`` makes it a helix."""

    name = "circle"

    def __init__(self, center_enu: Vec3, radius_m: float, period_s: float, revolutions: float,
                 climb_mps: float = 0.0):
        self.c, self.r, self.T, self.rev, self.climb = tuple(center_enu), radius_m, period_s, revolutions, climb_mps
        self.w = 2.0 * math.pi / period_s
        # θ(t) = w t²/(2T) for t < T, then w (t - T/2): total angle 2π·rev at t_end.
        self.duration_s = math.inf if revolutions <= 0 else (2 * math.pi * revolutions / self.w + self.T / 2)
        if revolutions > 0 and self.duration_s < self.T:
            self.duration_s = math.sqrt(2 * math.pi * revolutions * 2 * self.T / self.w)

    def _theta(self, t: float) -> tuple[float, float, float]:
        w, T = self.w, self.T
        if t < T:
            return w * t * t / (2 * T), w * t / T, w / T
        return w * (t - T / 2), w, 0.0

    def at(self, t_s: float) -> Setpoint:
        done = t_s >= self.duration_s
        t = min(t_s, self.duration_s)
        th, dth, ddth = self._theta(t)
        if done:
            dth = ddth = 0.0
        c, r = self.c, self.r
        cs, sn = math.cos(th), math.sin(th)
        pos = (c[0] + r * cs, c[1] + r * sn, c[2] + self.climb * t)
        vel = (-r * sn * dth, r * cs * dth, 0.0 if done else self.climb)
        acc = (-r * (cs * dth * dth + sn * ddth), r * (-sn * dth * dth + cs * ddth), 0.0)
        return Setpoint(pos, vel, acc, done=done)


class Sampled:
    """A trajectory given as timed points (``command_trajectory``): cubic Hermite between points when
    velocities are given, linear otherwise; holds the last point at the end."""

    name = "trajectory"

    def __init__(self, times_s: list[float], pos_enu: list[Vec3], vel_enu: list[Vec3] | None = None):
        if not times_s or len(times_s) != len(pos_enu) or (vel_enu is not None and len(vel_enu) != len(times_s)):
            raise ValueError("a trajectory needs as many times as points (and velocities, if any)")
        if any(b <= a for a, b in zip(times_s, times_s[1:])):
            raise ValueError("trajectory times must increase strictly")
        self.t = list(times_s)
        self.p = [tuple(p) for p in pos_enu]
        self.v = [tuple(v) for v in vel_enu] if vel_enu is not None else None
        self.duration_s = self.t[-1]

    def at(self, t_s: float) -> Setpoint:
        t = self.t
        if t_s <= t[0]:
            return Setpoint(self.p[0], done=False)
        if t_s >= t[-1]:
            return Setpoint(self.p[-1], done=True)
        i = bisect.bisect_right(t, t_s) - 1
        h = t[i + 1] - t[i]
        s = (t_s - t[i]) / h
        p0, p1 = self.p[i], self.p[i + 1]
        if self.v is None:
            return Setpoint(tuple(a + (b - a) * s for a, b in zip(p0, p1)),
                            tuple((b - a) / h for a, b in zip(p0, p1)))
        v0, v1 = self.v[i], self.v[i + 1]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        pos = tuple(h00 * a + h10 * h * va + h01 * b + h11 * h * vb for a, va, b, vb in zip(p0, v0, p1, v1))
        vel = tuple((d00 * a + d10 * h * va + d01 * b + d11 * h * vb) / h for a, va, b, vb in zip(p0, v0, p1, v1))
        return Setpoint(pos, vel)

    def extent(self) -> tuple[Vec3, Vec3]:
        """Lower and upper corners of the box the interpolated path stays in, exactly: the points and,
        between points with velocities, each cubic's extrema (where dp/ds, a quadratic, vanishes)."""
        times = list(self.t)
        if self.v is not None:
            for i in range(len(self.t) - 1):
                h = self.t[i + 1] - self.t[i]
                for k in range(3):
                    p0, p1, v0, v1 = self.p[i][k], self.p[i + 1][k], h * self.v[i][k], h * self.v[i + 1][k]
                    a, b, c = 6 * p0 + 3 * v0 - 6 * p1 + 3 * v1, -6 * p0 - 4 * v0 + 6 * p1 - 2 * v1, v0
                    if abs(a) < 1e-12:
                        roots = [-c / b] if abs(b) > 1e-12 else []
                    else:
                        disc = b * b - 4 * a * c
                        roots = [] if disc < 0 else [(-b + sq) / (2 * a) for sq in (math.sqrt(disc), -math.sqrt(disc))]
                    times += [self.t[i] + s * h for s in roots if 0.0 < s < 1.0]
        pts = [self.at(t).pos_enu for t in times]
        return tuple(min(q[k] for q in pts) for k in range(3)), tuple(max(q[k] for q in pts) for k in range(3))


class PaperLoop:
    """The paper's Sec. III-C manoeuvre from a start point (needs the 1 kHz gains and an ideal
    actuator: it asks for tens of N·m, see docs/paper-notes.md §6)."""

    name = "paper_loop"

    def __init__(self, params: PaperLoopParams, start_enu: Vec3):
        self._ref = PaperLoopReference(params, frames.vec_i_from_enu(start_enu))
        self.duration_s = self._ref.loop_end_s

    def at(self, t_s: float) -> Setpoint:
        r = self._ref.at(t_s)
        return Setpoint(frames.vec_enu_from_i(r.pos_i), q_id=r.q_id, omega_d_a=r.omega_d_a,
                        position_control=r.position_control, segment=r.segment, done=t_s >= self.duration_s)


BUILTIN = ("none", "hover", "waypoints", "circle", "helix", "paper_loop")


@dataclass(frozen=True)
class TrajectoryParams(Validated):
    """The built-in trajectory flown once take-off completes ('none': hold the take-off point)."""

    type: str = param("built-in trajectory started on reaching the take-off height", choices=BUILTIN)
    hover_enu_m: Vec3 = param("hover point", "m", lo=-1000.0, hi=1000.0)
    waypoints_enu_m: tuple[float, ...] = param("waypoints x1, y1, z1, x2, ... in world ENU", "m", lo=-1000.0, hi=1000.0)
    waypoint_hold_s: float = param("time at each waypoint", "s", lo=0.0, lo_open=True, hi=3600.0)
    circle_center_enu_m: Vec3 = param("circle/helix centre (z: height at the start)", "m", lo=-1000.0, hi=1000.0)
    circle_radius_m: float = param("circle/helix radius", "m", lo=0.0, lo_open=True, hi=1000.0)
    circle_period_s: float = param("time of one revolution at full speed", "s", lo=0.0, lo_open=True, hi=3600.0)
    circle_revolutions: float = param("revolutions (0: forever)", "", lo=0.0, hi=1000.0)
    helix_climb_mps: float = param("climb rate of the helix", "m/s", lo=-340.0, hi=340.0)
    paper_loop: PaperLoopParams

    def _validate(self) -> None:
        if len(self.waypoints_enu_m) % 3 != 0 or not self.waypoints_enu_m:
            self._fail("waypoints_enu_m", "must hold x, y, z for at least one waypoint")


def make_builtin(p: TrajectoryParams, start_enu: Vec3):
    """The source for ``p.type``; None for 'none'."""
    if p.type == "none":
        return None
    if p.type == "hover":
        return Hold(p.hover_enu_m)
    if p.type == "waypoints":
        w = p.waypoints_enu_m
        return Waypoints([tuple(w[i:i + 3]) for i in range(0, len(w), 3)], p.waypoint_hold_s)
    if p.type in ("circle", "helix"):
        return Circle(p.circle_center_enu_m, p.circle_radius_m, p.circle_period_s, p.circle_revolutions,
                      p.helix_climb_mps if p.type == "helix" else 0.0)
    return PaperLoop(p.paper_loop, start_enu)
