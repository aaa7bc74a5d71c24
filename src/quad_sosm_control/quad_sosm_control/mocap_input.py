"""Motion-capture input: validation, pose/twist pairing, velocity estimation. World ENU / body FLU.

The controller node turns ``PoseStamped``/``TwistStamped`` into ``PoseIn``/``TwistIn`` and hands
them here with two local times: ``rx_s``, the receive time on a monotonic clock (the node's steady
clock on a real flight; with ``use_sim_time`` the ROS clock, which in lockstep is the simulated time),
and ``clock_s``, the local ROS clock at that moment (the clock ``vrpn_mocap`` stamps with by default).
What comes out is a ``MocapState`` the flight core can use, or nothing, and every input that does not
become a state is counted under a reason, per stream (``InputCounters``).

Time. The failsafe runs on receive times (``MocapState.rx_s``), whatever a sample's stamp says.
Stamps are used for three things only: order within their own stream, the interval between samples
(the control law's dt; the capture interval when the server's clock stamps them), and pairing a pose
with its twist. A stamp further than ``max_stamp_offset_s`` from the local clock (after removing the
estimated constant offset, with ``estimate_stamp_offset``) is rejected with its own reason. No single
sample can lock the input out: when samples keep arriving but none was accepted for
``max_sample_gap_s`` of receive time, the stream is re-anchored on the next sample that passes the
per-sample checks (order and jump limits are taken from it afresh; the control law restarts).

``vrpn_mocap`` polls VRPN from a 100 Hz timer and publishes every pending report at once, so a faster
server delivers bursts: two or more poses (and twists) microseconds apart. Poses and twists wait in
small buffers (``pending_depth``, as the driver's KEEP_LAST 5) and pair by the nearest stamp within
``pair_tolerance_s``; once a pose is accepted, every older pose still waiting is dropped (counted
``unpaired``), so a late twist never pairs with an older pose after a newer one was accepted.
Pose differences are taken over at least ``min_difference_interval_s`` (the poses of one burst are
microseconds apart on the driver's clock: their difference is not a velocity).

Newest wins: when the node handles a sample, it takes whatever else its subscription queue already holds
(a burst, or the backlog of a controller starved of CPU) and hands the older ones in as ``superseded``:
counted, never computed on, so no command is made from data a backlog old.

Implausible values (finite but absurd) are rejected here, each with its reason, and never reach the
control law: a position outside the box the motion-capture volume can report, a jump from the last
accepted position larger than ``max_jump_m`` plus ``max_speed_mps`` times the interval, a twist faster
than ``max_speed_mps`` / ``max_angular_rate_rps``, a pose-difference velocity beyond the same limits.

Quaternion sign: q and -q are one attitude, but the SOSM's attitude error (eq. 16) is not
invariant to the sign. Some mocap servers flip the sign between samples (e.g. keeping w >= 0);
the accepted quaternion is made continuous with the previous one here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from quad_common.config import Validated, param
from quad_common.stamp_offset import StampOffset

from . import quaternion as qt
from .quaternion import Quat, Vec3

VELOCITY_SOURCES = ("twist", "pose_difference", "auto")


@dataclass(frozen=True)
class MocapInputParams(Validated):
    world_frame_id: str = param("frame_id the pose and twist must carry")
    velocity_source: str = param("'twist': velocities from the twist topic, paired with the pose by stamp; "
                                 "'pose_difference': estimated from successive poses (servers without "
                                 "velocities have no twist topic at all); 'auto': pose differences until a "
                                 "twist arrives, then the twist (decided while disarmed, kept while armed)",
                                 choices=VELOCITY_SOURCES)
    twist_angular_frame: str = param("frame of the twist's angular velocity; vrpn_mocap publishes the axis-angle "
                                     "of VRPN's vel_quat, q(t+dt) = vel_quat ⊗ q(t): the world frame",
                                     choices=("world", "body"))
    pair_tolerance_s: float = param("pose and twist pair when their stamps differ by at most this", "s",
                                    lo=0.0, hi=0.1)
    pending_depth: int = param("poses and twists kept waiting for their partner, per stream "
                               "(vrpn_mocap publishes KEEP_LAST 5)", "", lo=1, hi=64)
    velocity_filter_tau_s: float = param("time constant of the first-order filter on pose-difference "
                                         "velocities (0: none)", "s", lo=0.0, hi=1.0)
    min_difference_interval_s: float = param("pose differences are taken over at least this interval (the "
                                             "poses of one driver burst are microseconds apart)", "s",
                                             lo=0.0, hi=0.05)
    max_quaternion_norm_error: float = param("reject a quaternion whose norm differs from 1 by more", "",
                                             lo=0.0, lo_open=True, hi=0.5)
    max_sample_gap_s: float = param("a longer gap between samples restarts the velocity estimate and the "
                                    "control law; samples arriving with none accepted for this long "
                                    "re-anchor the stream", "s", lo=0.0, lo_open=True, hi=10.0)
    max_stamp_offset_s: float = param("reject a sample whose stamp differs from the local clock at its "
                                      "arrival (less the estimated offset) by more than this", "s",
                                      lo=0.0, lo_open=True, hi=3600.0)
    estimate_stamp_offset: bool = param("estimate a constant offset between the stamps and the local clock "
                                        "(the mocap PC's clock, vrpn_mocap use_vrpn_timestamps) and remove it")
    stamp_offset_window: int = param("the offset estimate is the median of the last this many poses' "
                                     "stamp - clock", "", lo=1, hi=1000)
    arena_min_enu_m: tuple[float, float, float] = param(
        "lowest corner of the box the motion-capture volume can report; outside: implausible_position "
        "(the flight envelope is the safety layer's geofence, not this)", "m", lo=-1000.0, hi=1000.0)
    arena_max_enu_m: tuple[float, float, float] = param("highest corner of that box", "m", lo=-1000.0, hi=1000.0)
    max_speed_mps: float = param("a velocity (twist or pose difference) faster than this is implausible", "m/s",
                                 lo=0.0, lo_open=True, hi=340.0)
    max_angular_rate_rps: float = param("an angular velocity faster than this is implausible", "rad/s",
                                        lo=0.0, lo_open=True, hi=1000.0)
    max_jump_m: float = param("a position further than this plus max_speed_mps times the interval from the "
                              "last accepted one is implausible", "m", lo=0.0, lo_open=True, hi=100.0)

    def _validate(self) -> None:
        if not all(a < b for a, b in zip(self.arena_min_enu_m, self.arena_max_enu_m)):
            self._fail("arena_max_enu_m", f"must be above arena_min_enu_m = {self.arena_min_enu_m} on every axis")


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

    stamp_s: float         # the pose's stamp as received (commands carry it back)
    dt_s: float            # stamp interval since the previous accepted sample (0: first; inf: re-anchored)
    pos_enu: Vec3
    vel_enu: Vec3
    q_enu_flu: Quat        # unit, sign-continuous with the previous sample
    omega_flu: Vec3
    rx_s: float = 0.0      # receive time (monotonic clock) when the sample became complete
    t_s: float = 0.0       # the stamp on the local clock: stamp_s - estimated offset


POSE_REASONS = ("superseded", "wrong_frame", "non_finite", "bad_quaternion", "implausible_position", "implausible_jump",
                "implausible_speed", "stamp_offset", "stale_stamp", "repeated_stamp", "unpaired")
TWIST_REASONS = ("superseded", "wrong_frame", "non_finite", "implausible_speed", "implausible_rate", "stamp_offset",
                 "stale_stamp", "repeated_stamp", "unpaired", "unused")
REJECT_REASONS = POSE_REASONS


@dataclass
class InputCounters:
    """poses = accepted + sum(rejected) + poses waiting; twists = paired + sum(twist_rejected) + waiting."""

    poses: int = 0
    twists: int = 0
    accepted: int = 0
    paired_twists: int = 0
    reanchored: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {r: 0 for r in POSE_REASONS})
    twist_rejected: dict[str, int] = field(default_factory=lambda: {r: 0 for r in TWIST_REASONS})

    @property
    def rejected_total(self) -> int:
        """Rejections that say something is wrong (superseded samples and twists unused by pose differences
        are not)."""
        return (sum(n for r, n in self.rejected.items() if r != "superseded")
                + sum(n for r, n in self.twist_rejected.items() if r not in ("unused", "superseded")))


def sim_receive_ns(clock_ns: int, stamp_local_ns: int, cap_ns: int) -> int:
    """Receive time [ns] of a sample in simulated time: the ROS clock, or the sample's stamp on the local
    clock when that is later, by at most ``cap_ns``.

    A lockstep sim publishes a step's /clock before the sample it releases at that stamp, yet the
    /clock can reach a node after the sample: DDS delivers the two topics independently. Measured
    2026-12-24: with the host loaded, the controller handled up to 14 poses (150 ms simulated) on a
    clock held behind them. The watchdog, which measures mocap age on the receive clock, then read
    "no motion capture for 0.15 s" as soon as that /clock arrived, and held level for one step. The
    sample cannot have been received before its stamp. ``cap_ns`` bounds what a stamp from the future
    can do: it delays the watchdog by at most that much."""
    return clock_ns + min(max(0, stamp_local_ns - clock_ns), cap_ns)


def _finite(*vals: float) -> bool:
    isfinite = math.isfinite          # a loop, not all() over a generator: ~2x faster on 8 values
    for v in vals:
        if not isfinite(v):
            return False
    return True


def _norm3(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


class MocapInput:
    def __init__(self, params: MocapInputParams):
        self.stamps = StampOffset(params.max_stamp_offset_s, params.estimate_stamp_offset, params.stamp_offset_window)
        self.params = params
        self.counters = InputCounters()
        self.last_reject: str | None = None
        self.source_latched = False                   # set by the flight core while armed
        self._source = "pose_difference" if params.velocity_source == "auto" else params.velocity_source
        self._last: MocapState | None = None
        self._anchor_lost = False
        self._last_pose_stamp: float | None = None    # newest pose stamp that was accepted or is waiting
        self._last_twist_stamp: float | None = None
        self._poses: list[tuple[PoseIn, float, float]] = []     # waiting for a twist: (pose, rx_s, t_s)
        self._twists: list[tuple[TwistIn, float]] = []          # waiting for a pose: (twist, rx_s)
        self._diff_base: MocapState | None = None     # the pose that differences are taken from
        self._last_rx_any: float | None = None

    @property
    def params(self) -> MocapInputParams:
        return self._params

    @params.setter
    def params(self, p: MocapInputParams) -> None:
        self._params = p
        self.stamps.configure(p.max_stamp_offset_s, p.estimate_stamp_offset, p.stamp_offset_window)

    # --- state ----------------------------------------------------------------------------------
    @property
    def last(self) -> MocapState | None:
        return self._last

    @property
    def source(self) -> str:
        """The velocity source in use: twist or pose_difference (auto resolved)."""
        return self._source

    @property
    def waiting(self) -> tuple[int, int]:
        """(poses, twists) waiting for their partner."""
        return len(self._poses), len(self._twists)

    @property
    def offset_s(self) -> float:
        """The constant stamp offset removed (stamp - local clock): the median estimate, or 0."""
        return self.stamps.offset_s

    @property
    def last_offset_s(self) -> float | None:
        """stamp - clock of the last pose that got as far as the clock check."""
        return self.stamps.last_s

    def explain(self) -> str | None:
        """Why nothing is being accepted, when the counters can tell (for a refusal), else None."""
        c = self.counters
        if c.poses == 0:
            return None
        r = self.last_reject
        if r == "stamp_offset" and self.last_offset_s is not None:
            return self.stamps.explain("motion-capture", "input.")
        if self._source == "twist" and c.twists == 0:
            return ("poses arrive but no twist (a server without velocities has no twist topic): "
                    "set input.velocity_source to pose_difference or auto")
        if r is not None:
            return f"motion capture rejected: {r.replace('_', ' ')}"
        return None

    # --- helpers --------------------------------------------------------------------------------
    def _reject(self, reason: str) -> None:
        self.counters.rejected[reason] += 1
        self.last_reject = reason

    def _reject_twist(self, reason: str) -> None:
        self.counters.twist_rejected[reason] += 1
        if reason != "unused":
            self.last_reject = reason

    def _order(self, stamp_s: float, last: float | None) -> str | None:
        if last is None:
            return None
        if stamp_s == last:
            return "repeated_stamp"
        return "stale_stamp" if stamp_s < last else None

    def _stamp_check(self, stamp_s: float, clock_s: float, is_pose: bool) -> bool:
        return self.stamps.check(stamp_s, clock_s, record=is_pose)    # poses alone make the estimate

    def _reanchor_due(self, rx_s: float) -> bool:
        """Samples keep coming but none was accepted for max_sample_gap_s: re-anchor on this one."""
        last = self._last
        if last is None or self._anchor_lost:
            return self._anchor_lost
        if rx_s - last.rx_s > self.params.max_sample_gap_s:
            self._anchor_lost = True
            self.counters.reanchored += 1
            self._last_pose_stamp = None
            self._last_twist_stamp = None
            self._drop_waiting()
            self._diff_base = None
        return self._anchor_lost

    def _drop_waiting(self) -> None:
        self.counters.rejected["unpaired"] += len(self._poses)
        self.counters.twist_rejected["unpaired"] += len(self._twists)
        self._poses.clear()
        self._twists.clear()

    def _plausible_pose(self, pose: PoseIn) -> str | None:
        p = self.params
        lo, hi = p.arena_min_enu_m, p.arena_max_enu_m
        x = pose.pos_enu
        if not (lo[0] <= x[0] <= hi[0] and lo[1] <= x[1] <= hi[1] and lo[2] <= x[2] <= hi[2]):
            return "implausible_position"
        last = self._last
        if last is not None and not self._anchor_lost:
            dt = max(0.0, pose.stamp_s - last.stamp_s)
            d = _norm3((x[0] - last.pos_enu[0], x[1] - last.pos_enu[1], x[2] - last.pos_enu[2]))
            if d > p.max_jump_m + p.max_speed_mps * dt:
                return "implausible_jump"
        return None

    # --- inputs ---------------------------------------------------------------------------------
    def on_pose(self, pose: PoseIn, rx_s: float, clock_s: float, superseded: bool = False) -> MocapState | None:
        """A pose received at ``rx_s`` on the receive clock, ``clock_s`` on the ROS clock; ``superseded``: a
        newer pose had arrived by the time it was handled (the node takes what its queue holds)."""
        self.counters.poses += 1
        p = self.params
        if superseded:
            self._reject("superseded")
            return None
        if pose.frame_id != p.world_frame_id:
            self._reject("wrong_frame")
            return None
        if not _finite(pose.stamp_s, *pose.pos_enu, *pose.q_enu_flu):
            self._reject("non_finite")
            return None
        if abs(qt.norm(pose.q_enu_flu) - 1.0) > p.max_quaternion_norm_error:
            self._reject("bad_quaternion")
            return None
        if not self._stamp_check(pose.stamp_s, clock_s, True):
            self._reject("stamp_offset")
            return None
        self._reanchor_due(rx_s)
        why = self._order(pose.stamp_s, self._last_pose_stamp) or self._plausible_pose(pose)
        if why is not None:
            self._reject(why)
            return None
        t_s = self.stamps.local_s(pose.stamp_s)
        if self._source == "pose_difference":
            st = self._accept_from_pose(pose, rx_s, t_s)
            if st is not None:
                self._last_pose_stamp = pose.stamp_s
            return st
        self._last_pose_stamp = pose.stamp_s
        best = self._nearest(pose.stamp_s, self._twists, True)
        if best is not None:
            self._poses.append((pose, rx_s, t_s))
            return self._accept(pose, t_s, self._twists[best][0], rx_s, twist_index=best,
                                pose_index=len(self._poses) - 1)
        self._poses.append((pose, rx_s, t_s))
        if len(self._poses) > p.pending_depth:
            del self._poses[0]
            self._reject("unpaired")
        return None

    def on_twist(self, twist: TwistIn, rx_s: float, clock_s: float, superseded: bool = False) -> MocapState | None:
        self.counters.twists += 1
        p = self.params
        if superseded:
            self._reject_twist("superseded" if self._source == "twist" else "unused")
            return None
        if self._source != "twist":
            if p.velocity_source == "auto" and not self.source_latched and self._valid_twist(twist, clock_s):
                self._source = "twist"        # the server streams velocities: pair from the next pose on
            self._reject_twist("unused")
            return None
        if not self._valid_twist(twist, clock_s):
            return None
        self._reanchor_due(rx_s)
        why = self._order(twist.stamp_s, self._last_twist_stamp)
        last = self._last
        if why is None and last is not None and not self._anchor_lost and \
                twist.stamp_s < last.stamp_s - p.pair_tolerance_s:
            why = "stale_stamp"               # older than the accepted pose: it can only pair with an older one
        if why is not None:
            self._reject_twist(why)
            return None
        self._last_twist_stamp = twist.stamp_s
        best = self._nearest(twist.stamp_s, self._poses, False)
        if best is not None:
            pose, _, t_s = self._poses[best]
            self._twists.append((twist, rx_s))
            return self._accept(pose, t_s, twist, rx_s, twist_index=len(self._twists) - 1, pose_index=best)
        self._twists.append((twist, rx_s))
        if len(self._twists) > p.pending_depth:
            del self._twists[0]
            self._reject_twist("unpaired")
        return None

    def _valid_twist(self, twist: TwistIn, clock_s: float) -> bool:
        p = self.params
        why = None
        if twist.frame_id != p.world_frame_id:
            why = "wrong_frame"
        elif not _finite(twist.stamp_s, *twist.vel_enu, *twist.omega):
            why = "non_finite"
        elif _norm3(twist.vel_enu) > p.max_speed_mps:
            why = "implausible_speed"
        elif _norm3(twist.omega) > p.max_angular_rate_rps:
            why = "implausible_rate"
        elif not self._stamp_check(twist.stamp_s, clock_s, False):
            why = "stamp_offset"
        if why is not None and self._source == "twist":
            self._reject_twist(why)
        return why is None

    def _nearest(self, stamp_s: float, entries: list, probe_is_pose: bool) -> int | None:
        """The waiting partner nearest in stamp within pair_tolerance_s. A twist stamped at or after its
        pose is preferred: vrpn_mocap handles a report's pose before its twist, and with its clock the
        messages of one burst are microseconds apart, so a twist is as near to the next pose as to its own."""
        tol = self.params.pair_tolerance_s
        best, best_d = None, math.inf
        for i, e in enumerate(entries):
            lag = (e[0].stamp_s - stamp_s) if probe_is_pose else (stamp_s - e[0].stamp_s)   # twist - pose
            if abs(lag) > tol:
                continue
            d = lag if lag >= 0.0 else tol - lag
            if d < best_d:
                best, best_d = i, d
        return best

    # --- acceptance -----------------------------------------------------------------------------
    def _unit_continuous(self, q: Quat) -> Quat:
        q = qt.normalize(q)
        last = self._last
        if last is not None:
            lw, lx, ly, lz = last.q_enu_flu
            if lw * q[0] + lx * q[1] + ly * q[2] + lz * q[3] < 0.0:
                q = (-q[0], -q[1], -q[2], -q[3])
        return q

    def _dt(self, stamp_s: float) -> float:
        if self._last is None:
            return 0.0
        return math.inf if self._anchor_lost else stamp_s - self._last.stamp_s

    def _accept(self, pose: PoseIn, t_s: float, twist: TwistIn, rx_s: float, twist_index: int,
                pose_index: int | None = None) -> MocapState:
        c = self.counters
        if pose_index is not None:
            c.rejected["unpaired"] += pose_index          # older poses still waiting: superseded
            del self._poses[:pose_index + 1]
        c.twist_rejected["unpaired"] += twist_index       # older twists still waiting
        del self._twists[:twist_index + 1]
        q = self._unit_continuous(pose.q_enu_flu)
        w = twist.omega
        if self.params.twist_angular_frame == "world":
            w = qt.rotate(qt.conj(q), w)
        st = MocapState(pose.stamp_s, self._dt(pose.stamp_s), pose.pos_enu, twist.vel_enu, q, w, rx_s, t_s)
        self._commit(st)
        c.paired_twists += 1
        return st

    def _commit(self, st: MocapState) -> None:
        self._last = st
        self._anchor_lost = False
        self.counters.accepted += 1
        self.last_reject = None

    def _accept_from_pose(self, pose: PoseIn, rx_s: float, t_s: float) -> MocapState | None:
        p = self.params
        q = self._unit_continuous(pose.q_enu_flu)
        last, base = self._last, self._diff_base
        dt = self._dt(pose.stamp_s)
        if last is None or base is None or dt > p.max_sample_gap_s:
            vel, w = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            base = None
        else:
            vel, w = last.vel_enu, last.omega_flu
            span = pose.stamp_s - base.stamp_s
            if span >= p.min_difference_interval_s and span > 0.0:
                raw_v = tuple((a - b) / span for a, b in zip(pose.pos_enu, base.pos_enu))
                dq = qt.mul(qt.conj(base.q_enu_flu), q)      # body-frame increment over the span
                ang = qt.angle(dq)
                s = math.sqrt(dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3])
                sign = 1.0 if dq[0] >= 0.0 else -1.0
                raw_w = (0.0, 0.0, 0.0) if s < 1e-15 else tuple(sign * c / s * ang / span for c in dq[1:])
                if _norm3(raw_v) > p.max_speed_mps or _norm3(raw_w) > p.max_angular_rate_rps:
                    self._reject("implausible_speed")
                    return None
                tau = p.velocity_filter_tau_s
                k = 1.0 if tau == 0.0 else 1.0 - math.exp(-span / tau)
                vel = tuple(o + (r - o) * k for o, r in zip(vel, raw_v))
                w = tuple(o + (r - o) * k for o, r in zip(w, raw_w))
                base = None
        st = MocapState(pose.stamp_s, dt, pose.pos_enu, vel, q, w, rx_s, t_s)
        self._commit(st)
        if base is None:
            self._diff_base = st
        return st
