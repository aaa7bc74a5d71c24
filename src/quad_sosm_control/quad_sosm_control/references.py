"""Reference signals for the controller, in the paper's frames (world I z-down, body A).

Each reference is a function of time since the reference started, returning a ``sosm.Reference``.
Heights are given positive up and turned into z_I = -height here, the one place that knows it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quad_common.config import Validated, param

from . import quaternion as qt
from .sosm import Reference

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class HoldReference:
    """Regulation to a fixed point with level attitude (paper Sec. III-B)."""

    pos_i: Vec3

    def at(self, t_s: float) -> Reference:
        return Reference(pos_i=self.pos_i, q_id=qt.IDENTITY, omega_d_a=(0.0, 0.0, 0.0),
                         position_control=True, segment=0)


@dataclass(frozen=True)
class PaperLoopParams(Validated):
    """The loop manoeuvre of Sec. III-C."""

    rise_height_m: float = param("height to rise to first", "m", lo=0.0, lo_open=True, hi=1000.0)
    loop_start_s: float = param("time at which the loops start (the rise lasts this long)", "s",
                                lo=0.0, lo_open=True, hi=3600.0)
    loop_rate_hz: float = param("loops per second", "Hz", lo=0.0, lo_open=True, hi=10000.0)
    loop_count: int = param("number of full loops", "", lo=1, hi=1000)
    loop_axis: str = param("body axis of the loops", choices=("x", "y"))
    recover_height_m: float = param("height regulated after the loops", "m", lo=0.0, lo_open=True, hi=1000.0)


SEGMENT_RISE, SEGMENT_LOOP, SEGMENT_RECOVER = 0, 1, 2


@dataclass(frozen=True)
class PaperLoopReference:
    """Rise with position control; loops with position control off (Ω_d constant, q_d its integral);
    then level and regulated at the recovery height above the start point (Sec. III-C)."""

    params: PaperLoopParams
    start_pos_i: Vec3

    @property
    def loop_end_s(self) -> float:
        p = self.params
        return p.loop_start_s + p.loop_count / p.loop_rate_hz

    def at(self, t_s: float) -> Reference:
        p = self.params
        x0, y0, _ = self.start_pos_i
        if t_s < p.loop_start_s:
            return Reference((x0, y0, -p.rise_height_m), qt.IDENTITY, (0.0, 0.0, 0.0), True, SEGMENT_RISE)
        if t_s < self.loop_end_s:
            rate = 2.0 * math.pi * p.loop_rate_hz
            axis = (1.0, 0.0, 0.0) if p.loop_axis == "x" else (0.0, 1.0, 0.0)
            angle = rate * (t_s - p.loop_start_s)
            return Reference((x0, y0, -p.rise_height_m), qt.from_axis_angle(axis, angle),
                             (rate * axis[0], rate * axis[1], 0.0), False, SEGMENT_LOOP)
        return Reference((x0, y0, -p.recover_height_m), qt.IDENTITY, (0.0, 0.0, 0.0), True, SEGMENT_RECOVER)
