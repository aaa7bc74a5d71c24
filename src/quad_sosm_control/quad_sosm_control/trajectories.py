"""Reference trajectories with the derivatives a tracking controller needs (position to snap,
yaw), world ENU, time in s since the start. Closed forms; tested against finite differences.
Jerk feeds Ω_d, snap feeds Ω̇_d (``flatness``).

Circles, helices and figure-eights are ramped in: the phase rate grows from 0 to ω over
``ramp_s`` with a smoothstep, so that velocity, acceleration and jerk start from zero (a vehicle
hovering at the start point is on the reference).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .flatness import FlatPoint
from .quaternion import Vec3


@dataclass(frozen=True)
class Phase:
    """φ(t) with φ' ramped in by a smoothstep over ``ramp_s``: ``at`` gives φ and its first three
    derivatives at t, ``derivatives`` the fourth as well."""

    omega_rps: float
    ramp_s: float

    def at(self, t: float) -> tuple[float, float, float, float]:
        return self.derivatives(t)[:4]

    def derivatives(self, t: float) -> tuple[float, float, float, float, float]:
        w, T = self.omega_rps, self.ramp_s
        if t <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if T <= 0.0 or t >= T:
            # φ over the ramp: ∫ w (3u² − 2u³) dt = w T (u³ − u⁴/2) at u = 1 -> w T / 2
            phi_ramp = w * T / 2.0 if T > 0.0 else 0.0
            return phi_ramp + w * (t - T if T > 0.0 else t), w, 0.0, 0.0, 0.0
        u = t / T
        return (w * T * (u ** 3 - u ** 4 / 2.0), w * (3 * u * u - 2 * u ** 3), w * (6 * u - 6 * u * u) / T,
                w * (6 - 12 * u) / (T * T), -12.0 * w / (T * T * T))


def _harmonic(amp: float, k: float, ph: tuple[float, ...], cos: bool) -> tuple[float, ...]:
    """f = amp·cos(kφ) (or sin) and its first four time derivatives (chain rule)."""
    phi, d1, d2, d3, d4 = ph
    a = k * phi
    c, s = math.cos(a), math.sin(a)
    a1, a2, a3, a4 = k * d1, k * d2, k * d3, k * d4
    if cos:
        # cos(a): −s a', −c a'² − s a'', s a'³ − 3 c a' a'' − s a''',
        #         c a'⁴ + 6 s a'² a'' − 3 c a''² − 4 c a' a''' − s a''''
        f = (c, -s * a1, -c * a1 * a1 - s * a2, s * a1 ** 3 - 3 * c * a1 * a2 - s * a3,
             c * a1 ** 4 + 6 * s * a1 * a1 * a2 - 3 * c * a2 * a2 - 4 * c * a1 * a3 - s * a4)
    else:
        # sin(a): c a', −s a'² + c a'', −c a'³ − 3 s a' a'' + c a''',
        #         s a'⁴ − 6 c a'² a'' − 3 s a''² − 4 s a' a''' + c a''''
        f = (s, c * a1, -s * a1 * a1 + c * a2, -c * a1 ** 3 - 3 * s * a1 * a2 + c * a3,
             s * a1 ** 4 - 6 * c * a1 * a1 * a2 - 3 * s * a2 * a2 - 4 * s * a1 * a3 + c * a4)
    return tuple(amp * v for v in f)


class Step:
    """Hold ``start`` until t = 0, then ``start + step`` (a unit-step test of the position loop)."""

    name = "step"

    def __init__(self, start_enu: Vec3, step_enu: Vec3):
        self.start, self.step = tuple(start_enu), tuple(step_enu)

    def at(self, t: float) -> FlatPoint:
        return FlatPoint(self.start if t < 0.0 else tuple(a + b for a, b in zip(self.start, self.step)))


class Circle:
    """Centre c, radius r, frequency f [Hz], counter-clockwise, starting at c + (r, 0, 0);
    ``climb_mps`` ≠ 0 makes it a helix (the climb ramps in with the phase)."""

    name = "circle"

    def __init__(self, center_enu: Vec3, radius_m: float, freq_hz: float, ramp_s: float, climb_mps: float = 0.0):
        self.c, self.r = tuple(center_enu), radius_m
        self.omega = 2.0 * math.pi * freq_hz
        self.phase = Phase(self.omega, ramp_s)
        self.climb_per_rad = climb_mps / self.omega if self.omega else 0.0

    def at(self, t: float) -> FlatPoint:
        ph = self.phase.derivatives(t)
        x = _harmonic(self.r, 1.0, ph, cos=True)
        y = _harmonic(self.r, 1.0, ph, cos=False)
        z = tuple(self.climb_per_rad * v for v in ph)
        return FlatPoint((self.c[0] + x[0], self.c[1] + y[0], self.c[2] + z[0]), (x[1], y[1], z[1]),
                         (x[2], y[2], z[2]), (x[3], y[3], z[3]), snap_enu=(x[4], y[4], z[4]))


class FigureEight:
    """Lemniscate of Gerono: x = r sin φ, y = (r/2) sin 2φ, about ``center``, starting at the centre."""

    name = "figure_eight"

    def __init__(self, center_enu: Vec3, radius_m: float, freq_hz: float, ramp_s: float):
        self.c, self.r = tuple(center_enu), radius_m
        self.phase = Phase(2.0 * math.pi * freq_hz, ramp_s)

    def at(self, t: float) -> FlatPoint:
        ph = self.phase.derivatives(t)
        x = _harmonic(self.r, 1.0, ph, cos=False)
        y = _harmonic(self.r / 2.0, 2.0, ph, cos=False)
        return FlatPoint((self.c[0] + x[0], self.c[1] + y[0], self.c[2]), (x[1], y[1], 0.0), (x[2], y[2], 0.0),
                         (x[3], y[3], 0.0), snap_enu=(x[4], y[4], 0.0))


@dataclass(frozen=True)
class PhaseInOut:
    """φ(t) from 0 to ``total_rad``: φ' ramped in by a smoothstep over ``ramp_s`` (``Phase``), held at ω,
    and ramped out by the mirror image, so that velocity, acceleration and jerk start and end at zero;
    ``total_rad`` = inf: no end. When ``total_rad`` is shorter than both ramps at full ω, the ramps
    shrink to cover half of it each (ω T_r = total)."""

    omega_rps: float
    ramp_s: float
    total_rad: float = math.inf

    def __post_init__(self) -> None:
        # what derivatives() needs at every sample, computed once (issue 14: it built a Phase per call);
        # the same expressions as before, so the same values
        ramp_used = min(self.ramp_s, self.total_rad / self.omega_rps)
        object.__setattr__(self, "_ramp_used_s", ramp_used)
        object.__setattr__(self, "_ramp", Phase(self.omega_rps, ramp_used))
        if math.isinf(self.total_rad):
            duration = math.inf
        else:
            duration = 2.0 * ramp_used + (self.total_rad - self.omega_rps * ramp_used) / self.omega_rps
        object.__setattr__(self, "_duration_s", duration)

    @property
    def ramp_used_s(self) -> float:
        return self._ramp_used_s

    @property
    def duration_s(self) -> float:
        return self._duration_s

    def derivatives(self, t: float) -> tuple[float, float, float, float, float]:
        ramp = self._ramp
        end = self._duration_s
        if t <= end - self._ramp_used_s:
            return ramp.derivatives(t)
        if t >= end:
            return self.total_rad, 0.0, 0.0, 0.0, 0.0
        # φ(t) = total − φ_in(end − t): odd derivatives keep their sign, even ones flip
        p, d1, d2, d3, d4 = ramp.derivatives(end - t)
        return self.total_rad - p, d1, -d2, d3, -d4


def harmonic(amp: float, k: float, ph: tuple[float, ...], cos: bool) -> tuple[float, ...]:
    """amp·cos(kφ) or amp·sin(kφ) and its first four time derivatives, from φ and its four."""
    return _harmonic(amp, k, ph, cos)
