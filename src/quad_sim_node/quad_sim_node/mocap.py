"""Motion-capture sensor model: what a Vicon/OptiTrack server + the vrpn_mocap driver deliver.

Samples are captured at ``rate_hz`` (at the first plant step at or after each sample instant) and
reach the driver ``latency_s`` (+ jitter) later, never out of order. The driver, as vrpn_mocap
(src/client.cpp, src/tracker.cpp): polls VRPN from a ``driver_poll_hz`` timer (its ``update_freq``,
100 Hz) and publishes every pending report at the poll instant, so a faster server gives bursts of
two or more poses published microseconds apart (``driver_message_spacing_s`` per message, pose then
twist of each report, in report order); stamps are the driver's clock at publication (``stamps:
driver``, its default) or the mocap PC's clock at the report (``server``, use_vrpn_timestamps), here
the capture time plus ``server_clock_offset_s``. The angular velocity is the axis-angle of VRPN's
vel_quat over vel_quat_dt, with q(t+dt) = vel_quat ⊗ q(t): world frame (``twist_angular_frame``). A
server that streams no velocities (``stream_velocity: false``) gives no twist at all.

Noise is white and seeded: position [m], attitude (a small rotation about a random axis, applied in
the body frame) [rad], velocity [m/s], angular velocity [rad/s]. Samples are lost at random
(``dropout_probability``) and during a scheduled outage window.
"""
from __future__ import annotations

import dataclasses
import math
import random
from collections import deque
from dataclasses import dataclass

from quad_common.config import Validated, param

from .rigid_body import PlantState

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class MocapParams(Validated):
    rate_hz: float = param("sample rate", "Hz", lo=1.0, hi=1000.0)
    latency_s: float = param("capture-to-publication delay", "s", lo=0.0, hi=1.0)
    jitter_s: float = param("standard deviation of extra latency (half-normal, capped at 3σ)", "s",
                            lo=0.0, hi=0.1)
    position_noise_m: float = param("position noise standard deviation per axis", "m", lo=0.0, hi=1000.0)
    attitude_noise_rad: float = param("attitude noise standard deviation per axis", "rad", lo=0.0, hi=6.2832)
    velocity_noise_mps: float = param("velocity noise standard deviation per axis", "m/s", lo=0.0, hi=340.0)
    angular_velocity_noise_rps: float = param("angular velocity noise standard deviation per axis",
                                              "rad/s", lo=0.0, hi=1000.0)
    dropout_probability: float = param("probability that a sample is lost", "", lo=0.0, hi=1.0)
    outage_start_s: float = param("start of a window with no samples at all (simulated time)", "s", lo=0.0, hi=3600.0)
    outage_duration_s: float = param("length of that window (0: none)", "s", lo=0.0, hi=3600.0)
    twist_angular_frame: str = param("frame of the published angular velocity (vrpn_mocap: world)",
                                     choices=("world", "body"))
    stream_velocity: bool = param("the server streams velocities: the driver publishes a twist topic (created "
                                  "at the first twist, as vrpn_mocap does); false: no twist topic at all")
    driver_poll_hz: float = param("the driver's poll rate (vrpn_mocap update_freq): reports are published at its "
                                  "instants, in bursts when the server is faster (0: at once)", "Hz",
                                  lo=0.0, hi=10000.0)
    driver_message_spacing_s: float = param("time between two messages the driver publishes in one poll (their "
                                            "stamps differ by this with driver stamps)", "s", lo=0.0, hi=0.001)
    stamps: str = param("'driver': the driver's clock at publication (vrpn_mocap default); 'server': the mocap "
                        "PC's clock at capture (use_vrpn_timestamps)", choices=("driver", "server"))
    server_clock_offset_s: float = param("the mocap PC's clock minus the local clock (stamps: server)", "s",
                                         lo=-1.0e6, hi=1.0e6)
    seed: int = param("random seed of noise and dropouts", "", lo=0, hi=2 ** 31 - 1)


@dataclass(frozen=True, slots=True)
class MocapSample:
    """One motion-capture sample, world ENU / body FLU."""

    stamp_s: float     # capture time [s]
    release_s: float   # publication time [s] (the driver's poll instant)
    pos_w: Vec3        # [m]
    q_wb: Quat         # body FLU -> world ENU
    vel_w: Vec3        # [m/s]
    omega: Vec3        # [rad/s], in world or body frame as MocapParams.twist_angular_frame says
    pose_stamp_s: float = 0.0    # header stamps as the driver publishes them [s, sim clock + offset]
    twist_stamp_s: float = 0.0


def _qmul(p: Quat, q: Quat) -> Quat:
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw)


def _rotate(q: Quat, v: Vec3) -> Vec3:
    r = _qmul(_qmul(q, (0.0, v[0], v[1], v[2])), (q[0], -q[1], -q[2], -q[3]))
    return (r[1], r[2], r[3])


class MocapSensor:
    def __init__(self, params: MocapParams, t0_s: float = 0.0):
        self.params = params
        self.period_s = 1.0 / params.rate_hz
        self._rng = random.Random(params.seed)
        self._next_index = int(math.ceil(t0_s * params.rate_hz - 1e-9))
        self._queue: deque[MocapSample] = deque()
        self._last_release = -math.inf
        self._burst_at = -math.inf       # publication instant of the current burst, and messages in it
        self._burst_n = 0
        self.captured = 0
        self.dropped = 0

    @property
    def next_capture_s(self) -> float:
        return self._next_index * self.period_s

    def due(self, t_s: float) -> bool:
        """A capture is due at plant time t (the first step at or after the sample instant)."""
        return t_s >= self.next_capture_s - 1e-9

    def capture(self, t_s: float, s: PlantState) -> None:
        p = self.params
        self._next_index += 1
        in_outage = p.outage_duration_s > 0.0 and p.outage_start_s <= t_s < p.outage_start_s + p.outage_duration_s
        if in_outage or (p.dropout_probability > 0.0 and self._rng.random() < p.dropout_probability):
            self.dropped += 1
            return
        g = self._rng.gauss
        sp, sa, sv, sw = p.position_noise_m, p.attitude_noise_rad, p.velocity_noise_mps, p.angular_velocity_noise_rps
        pos = (s.pos_w[0] + g(0, sp), s.pos_w[1] + g(0, sp), s.pos_w[2] + g(0, sp)) if sp else s.pos_w
        q = s.q_wb
        if sa:
            rx, ry, rz = g(0, sa), g(0, sa), g(0, sa)
            ang = math.sqrt(rx * rx + ry * ry + rz * rz)
            if ang > 0.0:
                k = math.sin(0.5 * ang) / ang
                q = _qmul(q, (math.cos(0.5 * ang), rx * k, ry * k, rz * k))
        vel = (s.vel_w[0] + g(0, sv), s.vel_w[1] + g(0, sv), s.vel_w[2] + g(0, sv)) if sv else s.vel_w
        w = s.omega_b
        if p.twist_angular_frame == "world":
            w = _rotate(s.q_wb, w)
        if sw:
            w = (w[0] + g(0, sw), w[1] + g(0, sw), w[2] + g(0, sw))
        extra = min(abs(g(0, p.jitter_s)), 3 * p.jitter_s) if p.jitter_s else 0.0
        release = max(t_s + p.latency_s + extra, self._last_release)
        self._last_release = release
        if p.driver_poll_hz > 0.0:       # published at the driver's next poll instant
            release = math.ceil(release * p.driver_poll_hz - 1e-9) / p.driver_poll_hz
        self._queue.append(MocapSample(t_s, release, pos, q, vel, w))
        self.captured += 1

    @property
    def next_release_s(self) -> float:
        return self._queue[0].release_s if self._queue else math.inf

    def released(self, t_s: float) -> list[MocapSample]:
        out = []
        p = self.params
        while self._queue and self._queue[0].release_s <= t_s + 1e-12:
            s = self._queue.popleft()
            if s.release_s != self._burst_at:
                self._burst_at, self._burst_n = s.release_s, 0
            if p.stamps == "server":
                ps = ts = s.stamp_s + p.server_clock_offset_s
            else:
                ps = s.release_s + self._burst_n * p.driver_message_spacing_s
                ts = ps + p.driver_message_spacing_s
            self._burst_n += 2
            out.append(dataclasses.replace(s, pose_stamp_s=ps, twist_stamp_s=ts))
        return out
