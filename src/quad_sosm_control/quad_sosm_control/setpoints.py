"""Position setpoints and trajectories in world ENU (what users and ROS topics speak), time in s.

Every source answers ``at(t)`` with a ``Setpoint``: position (and, where known, velocity,
acceleration, jerk and snap) in ENU, plus an attitude part in the paper's frames that only the paper's
loop uses. ``t`` is the time since the source started. Tracking mode feeds the jerk forward into Ω_d
and the snap into Ω̇_d; the take-off/landing profile and the circle keep the acceleration continuous
(a reference that stops dead at speed makes a tracking controller overshoot).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from quad_common.config import Validated, param

from . import quaternion as qt
from .quaternion import Quat, Vec3
from .references import PaperLoopParams, PaperLoopReference
from .trajectories import PhaseInOut, harmonic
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
    snap_enu: Vec3 = ZERO          # [m/s⁴] (tracking mode: Ω̇_d feed-forward)


class Hold:
    name = "hold"

    def __init__(self, pos_enu: Vec3):
        self.pos_enu = tuple(pos_enu)

    def at(self, t_s: float) -> Setpoint:
        return Setpoint(self.pos_enu, done=True)


class Ramp:
    """Straight line from a to b at constant speed (take-off, landing; ``takeoff_landing_profile: ramp``)."""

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


class SmoothRamp:
    """Straight line from a to b, at rest at both ends, cruising at ``speed_mps``; the speed rises and
    falls along a quintic smootherstep v(u) = v (10u³ − 15u⁴ + 6u⁵) over T_a, so acceleration and jerk
    are continuous and the acceleration peaks at 15 v / (8 T_a) = ``accel_mps2``. A distance too
    short to reach the speed lowers it to √(8 a d / 15) (no cruise)."""

    name = "smooth_ramp"

    def __init__(self, a_enu: Vec3, b_enu: Vec3, speed_mps: float, accel_mps2: float):
        self.a, self.b = tuple(a_enu), tuple(b_enu)
        d = math.dist(self.a, self.b)
        self._dir = tuple((bb - aa) / d for aa, bb in zip(self.a, self.b)) if d > 0.0 else ZERO
        v = min(speed_mps, math.sqrt(8.0 * accel_mps2 * d / 15.0))
        self._v = v
        self._ta = 15.0 * v / (8.0 * accel_mps2) if v > 0.0 else 0.0
        self._d = d
        self.duration_s = 0.0 if d <= 0.0 else 2.0 * self._ta + (d - v * self._ta) / v

    def _accel_phase(self, t: float) -> tuple[float, float, float, float, float]:
        """Path length and its four derivatives, t in [0, T_a]."""
        v, ta = self._v, self._ta
        u = t / ta
        return (v * ta * (u ** 6 - 3.0 * u ** 5 + 2.5 * u ** 4), v * (6.0 * u ** 5 - 15.0 * u ** 4 + 10.0 * u ** 3),
                v / ta * (30.0 * u ** 4 - 60.0 * u ** 3 + 30.0 * u * u),
                v / ta ** 2 * (120.0 * u ** 3 - 180.0 * u * u + 60.0 * u), v / ta ** 3 * (360.0 * u * u - 360.0 * u + 60.0))

    def path(self, t_s: float) -> tuple[float, float, float, float, float]:
        """s(t) along the line [m] and its derivatives up to the fourth."""
        end, ta = self.duration_s, self._ta
        if t_s <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if t_s >= end:
            return self._d, 0.0, 0.0, 0.0, 0.0
        if t_s < ta:
            return self._accel_phase(t_s)
        if t_s <= end - ta:
            return self._v * ta / 2.0 + self._v * (t_s - ta), self._v, 0.0, 0.0, 0.0
        # s(t) = d − s_acc(end − t): odd derivatives keep their sign, even ones flip
        p, d1, d2, d3, d4 = self._accel_phase(end - t_s)
        return self._d - p, d1, -d2, d3, -d4

    def at(self, t_s: float) -> Setpoint:
        if t_s >= self.duration_s:
            return Setpoint(self.b, done=True)
        p, v, acc, jerk, snap = self.path(t_s)
        u = self._dir
        return Setpoint(tuple(aa + p * k for aa, k in zip(self.a, u)), tuple(v * k for k in u), tuple(acc * k for k in u),
                        tuple(jerk * k for k in u), snap_enu=tuple(snap * k for k in u))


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
    """Horizontal circle at angle 0 from centre + (r, 0, 0), counter-clockwise seen from above;
    ``climb_mps`` makes it a helix. The angular rate rises from 0 to 2π/period over half a period
    (a smoothstep) and, for a finite number of revolutions, falls back to 0 the same way at the end,
    so the reference starts and ends at rest with the acceleration continuous; jerk and snap are
    given (``trajectories.PhaseInOut``; tracking mode feeds them into Ω_d and Ω̇_d)."""

    name = "circle"

    def __init__(self, center_enu: Vec3, radius_m: float, period_s: float, revolutions: float,
                 climb_mps: float = 0.0):
        self.c, self.r, self.T, self.rev, self.climb = tuple(center_enu), radius_m, period_s, revolutions, climb_mps
        self.w = 2.0 * math.pi / period_s
        self.phase = PhaseInOut(self.w, period_s / 2.0, math.inf if revolutions <= 0 else 2.0 * math.pi * revolutions)
        self.duration_s = self.phase.duration_s
        self._climb_per_rad = climb_mps / self.w

    def at(self, t_s: float) -> Setpoint:
        ph = self.phase.derivatives(t_s)
        x = harmonic(self.r, 1.0, ph, cos=True)
        y = harmonic(self.r, 1.0, ph, cos=False)
        z = tuple(self._climb_per_rad * v for v in ph)
        c = self.c
        return Setpoint((c[0] + x[0], c[1] + y[0], c[2] + z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]),
                        (x[3], y[3], z[3]), done=t_s >= self.duration_s, snap_enu=(x[4], y[4], z[4]))


# Hermite bases as polynomial coefficients in s (s⁰ … s⁵), in the order of the data they weigh.
_CUBIC = ((1.0, 0.0, -3.0, 2.0), (0.0, 1.0, -2.0, 1.0), (0.0, 0.0, 3.0, -2.0), (0.0, 0.0, -1.0, 1.0))  # p0 h·v0 p1 h·v1
_QUINTIC = ((1.0, 0.0, 0.0, -10.0, 15.0, -6.0), (0.0, 1.0, 0.0, -6.0, 8.0, -3.0),        # p0, h·v0
            (0.0, 0.0, 0.5, -1.5, 1.5, -0.5), (0.0, 0.0, 0.0, 0.5, -1.0, 0.5),           # h²·a0, h²·a1
            (0.0, 0.0, 0.0, -4.0, 7.0, -3.0), (0.0, 0.0, 0.0, 10.0, -15.0, 6.0))         # h·v1, p1


def _poly_derivatives(c: tuple[float, ...], s: float) -> list[float]:
    """The polynomial Σ c_i sⁱ and its first four derivatives in s."""
    out = []
    for k in range(5):
        v = 0.0
        for i in range(k, len(c)):
            f = 1.0
            for m in range(i - k + 1, i + 1):
                f *= m
            v += c[i] * f * s ** (i - k)
        out.append(v)
    return out


class Sampled:
    """A trajectory given as timed points (``command_trajectory``), holding the last point at the end:
    linear between points without velocities; cubic Hermite with velocities (C¹: acceleration
    piecewise linear, jerk piecewise constant); quintic Hermite with velocities and accelerations
    (C²: jerk continuous, snap piecewise linear). Derivatives of the interpolant itself."""

    name = "trajectory"

    def __init__(self, times_s: list[float], pos_enu: list[Vec3], vel_enu: list[Vec3] | None = None,
                 acc_enu: list[Vec3] | None = None):
        if not times_s or len(times_s) != len(pos_enu) or (vel_enu is not None and len(vel_enu) != len(times_s)) \
                or (acc_enu is not None and (vel_enu is None or len(acc_enu) != len(times_s))):
            raise ValueError("a trajectory needs as many times as points (and velocities, and accelerations, if any; "
                             "accelerations only with velocities)")
        if any(b <= a for a, b in zip(times_s, times_s[1:])):
            raise ValueError("trajectory times must increase strictly")
        self.t = list(times_s)
        self.p = [tuple(p) for p in pos_enu]
        self.v = [tuple(v) for v in vel_enu] if vel_enu is not None else None
        self.a = [tuple(a) for a in acc_enu] if acc_enu is not None else None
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
        if self.a is None:
            bases, data = _CUBIC, [p0, tuple(h * x for x in v0), p1, tuple(h * x for x in v1)]
        else:
            a0, a1 = self.a[i], self.a[i + 1]
            bases = _QUINTIC
            data = [p0, tuple(h * x for x in v0), tuple(h * h * x for x in a0), tuple(h * h * x for x in a1),
                    tuple(h * x for x in v1), p1]
        der = [_poly_derivatives(b, s) for b in bases]            # der[basis][k]: d^k/ds^k
        out = []
        for k in range(5):                                        # d^k/dt^k = h^-k d^k/ds^k
            out.append(tuple(sum(der[j][k] * data[j][ax] for j in range(len(bases))) / h ** k for ax in range(3)))
        return Setpoint(out[0], out[1], out[2], out[3], snap_enu=out[4])

    def extent(self) -> tuple[Vec3, Vec3]:
        """Lower and upper corners of the box the interpolated path stays in: the points and, between points
        with velocities, each cubic's extrema (where dp/ds, a quadratic, vanishes), exactly; with
        accelerations (quintic segments, dp/ds a quartic) the path sampled at 64 points per segment."""
        times = list(self.t)
        if self.a is not None:
            for i in range(len(self.t) - 1):
                times += [self.t[i] + (self.t[i + 1] - self.t[i]) * k / 64 for k in range(1, 64)]
        elif self.v is not None:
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
    takeoff_landing_profile: str = param("shape of the take-off and landing references: 'ramp' (constant speed, "
                                         "starts and stops dead) or 'smooth' (acceleration continuous, "
                                         "limited to takeoff_landing_accel_mps2)", choices=("ramp", "smooth"))
    takeoff_landing_accel_mps2: float = param("largest acceleration of the smooth take-off and landing profiles",
                                              "m/s²", lo=0.1, hi=20.0)
    setpoint_profile: str = param("how a command_pose setpoint is flown to: 'step' (the reference jumps to it) or "
                                  "'smooth' (a smooth-ramp profile from the reference at setpoint_speed_mps, "
                                  "setpoint_accel_mps2)", choices=("step", "smooth"))
    setpoint_speed_mps: float = param("cruise speed toward a smooth setpoint", "m/s", lo=0.05, hi=10.0)
    setpoint_accel_mps2: float = param("largest acceleration toward a smooth setpoint", "m/s²", lo=0.1, hi=20.0)
    paper_loop: PaperLoopParams

    def _validate(self) -> None:
        if len(self.waypoints_enu_m) % 3 != 0 or not self.waypoints_enu_m:
            self._fail("waypoints_enu_m", "must hold x, y, z for at least one waypoint")


def takeoff_landing(p: TrajectoryParams, a_enu: Vec3, b_enu: Vec3, speed_mps: float):
    """The take-off or landing reference from a to b at ``speed_mps``, in the profile ``p`` names."""
    if p.takeoff_landing_profile == "smooth":
        return SmoothRamp(a_enu, b_enu, speed_mps, p.takeoff_landing_accel_mps2)
    return Ramp(a_enu, b_enu, speed_mps)


def pose_setpoint(p: TrajectoryParams, from_enu: Vec3, to_enu: Vec3):
    """The source for a position setpoint: held at once ('step'), or reached along a smooth ramp from the
    current reference ('smooth': a stepped reference asks a stiff loop for its whole authority)."""
    if p.setpoint_profile == "smooth" and math.dist(from_enu, to_enu) > 0.0:
        return SmoothRamp(from_enu, to_enu, p.setpoint_speed_mps, p.setpoint_accel_mps2)
    return Hold(to_enu)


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
