"""Motion-capture input: validation, pose/twist pairing, velocity estimation. World ENU / body FLU.

The controller node turns ``PoseStamped``/``TwistStamped`` into ``PoseIn``/``TwistIn`` and hands
them here; what comes out is a ``MocapState`` the flight core can use, or nothing (and a counter
says why). Nothing non-finite, no quaternion far from unit norm, no stamp older than or equal to
the last accepted one, and no message in another frame ever gets through.

Quaternion sign: q and -q are one attitude, but the SOSM's attitude error (eq. 16) is not
invariant to the sign. Some mocap servers flip the sign between samples (e.g. keeping w >= 0);
the accepted quaternion is made continuous with the previous one here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from quad_common.config import Validated, param

from . import quaternion as qt
from .quaternion import Quat, Vec3


@dataclass(frozen=True)
class MocapInputParams(Validated):
    world_frame_id: str = param("frame_id the pose and twist must carry")
    velocity_source: str = param("'twist': velocities from the twist topic, paired with the pose by "
                                 "stamp; 'pose_difference': estimated from successive poses",
                                 choices=("twist", "pose_difference"))
    twist_angular_frame: str = param("frame of the twist's angular velocity", choices=("world", "body"))
    pair_tolerance_s: float = param("pose and twist pair when their stamps differ by at most this", "s",
                                    lo=0.0, hi=0.1)
    velocity_filter_tau_s: float = param("time constant of the first-order filter on pose-difference "
                                         "velocities (0: none)", "s", lo=0.0, hi=1.0)
    max_quaternion_norm_error: float = param("reject a quaternion whose norm differs from 1 by more", "",
                                             lo=0.0, lo_open=True, hi=0.5)
    max_sample_gap_s: float = param("a longer gap between samples restarts the velocity estimate", "s",
                                    lo=0.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class PoseIn:
    stamp_s: float
    frame_id: str
    pos_enu: Vec3
    q_enu_flu: Quat


@dataclass(frozen=True, slots=True)
class TwistIn:
    stamp_s: float
    frame_id: str
    vel_enu: Vec3
    omega: Vec3            # world ENU or body FLU, as MocapInputParams.twist_angular_frame says


@dataclass(frozen=True, slots=True)
class MocapState:
    """A validated motion-capture sample, ready for the controller (ENU/FLU)."""

    stamp_s: float
    dt_s: float            # since the previous accepted sample (0 for the first)
    pos_enu: Vec3
    vel_enu: Vec3
    q_enu_flu: Quat        # unit, sign-continuous with the previous sample
    omega_flu: Vec3


REJECT_REASONS = ("non_finite", "bad_quaternion", "stale_stamp", "repeated_stamp", "wrong_frame", "unpaired")


@dataclass
class InputCounters:
    poses: int = 0
    twists: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {r: 0 for r in REJECT_REASONS})

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class MocapInput:
    def __init__(self, params: MocapInputParams):
        self.params = params
        self.counters = InputCounters()
        self.last_reject: str | None = None
        self._last: MocapState | None = None
        self._pending_pose: PoseIn | None = None
        self._twists: list[TwistIn] = []

    @property
    def last(self) -> MocapState | None:
        return self._last

    def _reject(self, reason: str) -> None:
        self.counters.rejected[reason] += 1
        self.last_reject = reason

    def _check_stamp(self, stamp_s: float) -> bool:
        if self._last is not None:
            if stamp_s == self._last.stamp_s:
                self._reject("repeated_stamp")
                return False
            if stamp_s < self._last.stamp_s:
                self._reject("stale_stamp")
                return False
        return True

    def on_pose(self, pose: PoseIn) -> MocapState | None:
        self.counters.poses += 1
        p = self.params
        if pose.frame_id != p.world_frame_id:
            self._reject("wrong_frame")
            return None
        if not _finite(pose.stamp_s, *pose.pos_enu, *pose.q_enu_flu):
            self._reject("non_finite")
            return None
        n = qt.norm(pose.q_enu_flu)
        if abs(n - 1.0) > p.max_quaternion_norm_error:
            self._reject("bad_quaternion")
            return None
        if not self._check_stamp(pose.stamp_s):
            return None
        if self._pending_pose is not None and pose.stamp_s == self._pending_pose.stamp_s:
            self._reject("repeated_stamp")      # the first of two equal stamps stays, waiting for its twist
            return None
        if p.velocity_source == "pose_difference":
            return self._accept_from_pose(pose)
        twist = self._take_twist(pose.stamp_s)
        if twist is None:
            if self._pending_pose is not None:
                self._reject("unpaired")
            self._pending_pose = pose
            return None
        return self._accept(pose, twist)

    def on_twist(self, twist: TwistIn) -> MocapState | None:
        self.counters.twists += 1
        p = self.params
        if p.velocity_source != "twist":
            return None
        if twist.frame_id != p.world_frame_id:
            self._reject("wrong_frame")
            return None
        if not _finite(twist.stamp_s, *twist.vel_enu, *twist.omega):
            self._reject("non_finite")
            return None
        pend = self._pending_pose
        if pend is not None and abs(pend.stamp_s - twist.stamp_s) <= p.pair_tolerance_s:
            self._pending_pose = None
            return self._accept(pend, twist)
        self._twists.append(twist)
        if len(self._twists) > 8:
            del self._twists[0]
        return None

    def _take_twist(self, stamp_s: float) -> TwistIn | None:
        tol = self.params.pair_tolerance_s
        best = None
        for tw in self._twists:
            if abs(tw.stamp_s - stamp_s) <= tol and (best is None or
                                                     abs(tw.stamp_s - stamp_s) < abs(best.stamp_s - stamp_s)):
                best = tw
        if best is not None:
            self._twists = [tw for tw in self._twists if tw.stamp_s > best.stamp_s]
        return best

    def _unit_continuous(self, q: Quat) -> Quat:
        q = qt.normalize(q)
        last = self._last
        if last is not None:
            lw, lx, ly, lz = last.q_enu_flu
            if lw * q[0] + lx * q[1] + ly * q[2] + lz * q[3] < 0.0:
                q = (-q[0], -q[1], -q[2], -q[3])
        return q

    def _dt(self, stamp_s: float) -> float:
        return 0.0 if self._last is None else stamp_s - self._last.stamp_s

    def _accept(self, pose: PoseIn, twist: TwistIn) -> MocapState:
        q = self._unit_continuous(pose.q_enu_flu)
        w = twist.omega
        if self.params.twist_angular_frame == "world":
            w = qt.rotate(qt.conj(q), w)
        st = MocapState(pose.stamp_s, self._dt(pose.stamp_s), pose.pos_enu, twist.vel_enu, q, w)
        self._last = st
        self.counters.accepted += 1
        return st

    def _accept_from_pose(self, pose: PoseIn) -> MocapState:
        q = self._unit_continuous(pose.q_enu_flu)
        last = self._last
        dt = self._dt(pose.stamp_s)
        if last is None or dt > self.params.max_sample_gap_s:
            vel, w = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            raw_v = tuple((a - b) / dt for a, b in zip(pose.pos_enu, last.pos_enu))
            dq = qt.mul(qt.conj(last.q_enu_flu), q)      # body-frame increment over dt
            ang = qt.angle(dq)
            s = math.sqrt(dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3])
            sign = 1.0 if dq[0] >= 0.0 else -1.0
            raw_w = (0.0, 0.0, 0.0) if s < 1e-15 else tuple(sign * c / s * ang / dt for c in dq[1:])
            tau = self.params.velocity_filter_tau_s
            k = 1.0 if tau == 0.0 else 1.0 - math.exp(-dt / tau)
            vel = tuple(o + (r - o) * k for o, r in zip(last.vel_enu, raw_v))
            w = tuple(o + (r - o) * k for o, r in zip(last.omega_flu, raw_w))
        st = MocapState(pose.stamp_s, dt, pose.pos_enu, vel, q, w)
        self._last = st
        self.counters.accepted += 1
        return st
