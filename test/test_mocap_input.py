"""The input layer against the real driver's conventions and against samples built to break it.

The driver's conventions come from vrpn_mocap's source (src/client.cpp, src/tracker.cpp): a 100 Hz poll
that publishes every pending report at once, stamps from its own clock (or the mocap PC's), world-frame
angular velocity, no twist topic for a server without velocities. The streams here are built from the
simulator's driver model (quad_sim_node/mocap.py), a second implementation written from that source.
"""
from __future__ import annotations

import dataclasses
import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import ctrl_params, sim_params
from quad_sim_node.mocap import MocapSensor
from quad_sim_node.rigid_body import PlantState
from quad_sosm_control.flight_core import FlightCore
from quad_sosm_control.mocap_input import MocapInput, PoseIn, TwistIn
from quad_sosm_control.supervisor import AIRBORNE, Failsafe, FlightState

LEVEL = (1.0, 0.0, 0.0, 0.0)


def input_params(**over):
    return dataclasses.replace(ctrl_params().input, **over)


def core_params(mode="paper", **inp):
    p = ctrl_params()
    return dataclasses.replace(p, mode=mode, input=dataclasses.replace(p.input, **inp))


def invariant(m: MocapInput) -> None:
    """Every input is accepted, rejected under a reason, or still waiting for its partner."""
    c = m.counters
    wp, wt = m.waiting
    assert c.poses == c.accepted + sum(c.rejected.values()) + wp, c
    assert c.twists == c.paired_twists + sum(c.twist_rejected.values()) + wt, c


def driver_stream(rate_hz, seconds=2.0, z=1.0, **mocap):
    """(kind, msg, rx_s) as the driver publishes them: the sim's sensor + driver model, at rest at z."""
    p = dataclasses.replace(sim_params().mocap, rate_hz=rate_hz, **mocap)
    s = MocapSensor(p)
    st_ = PlantState((0.0, 0.0, z), (0.0, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0))
    out, t = [], 0.0
    while t < seconds:
        if s.due(t):
            s.capture(t, st_)
        for o in s.released(t):
            out.append(("pose", PoseIn(o.pose_stamp_s, "world", o.pos_w, o.q_wb), t))
            if p.stream_velocity:
                out.append(("twist", TwistIn(o.twist_stamp_s, "world", o.vel_w, o.omega), t))
        t = round(t + 0.001, 9)
    return out


def deliver(m, stream, order="as_published"):
    """Per poll, in the order the executor may take them: as published (P1 T1 P2 T2) or poses first."""
    polls = {}
    for e in stream:
        polls.setdefault(e[2], []).append(e)
    accepted = []
    for rx, es in polls.items():
        if order == "poses_first":
            es = [e for e in es if e[0] == "pose"] + [e for e in es if e[0] == "twist"]
        elif order == "twists_first":
            es = [e for e in es if e[0] == "twist"] + [e for e in es if e[0] == "pose"]
        for kind, msg, _ in es:
            r = (m.on_pose if kind == "pose" else m.on_twist)(msg, rx, rx)
            if r is not None:
                accepted.append(r)
    return accepted


# --- bursts and pairing ---------------------------------------------------------------------------
@pytest.mark.parametrize("rate_hz", [75.0, 120.0, 240.0])
@pytest.mark.parametrize("order", ["as_published", "poses_first", "twists_first"])
def test_every_pose_of_a_burst_gets_a_state(rate_hz, order):
    """Bursts of 2-3 reports per poll, microseconds apart, taken in any order: every pose is accepted
    (each gets a command), with a positive interval, and nothing is left over or lost."""
    m = MocapInput(input_params(velocity_source="twist"))
    stream = driver_stream(rate_hz)
    acc = deliver(m, stream, order)
    n_poses = sum(1 for e in stream if e[0] == "pose")
    assert len(acc) == n_poses == m.counters.accepted
    assert all(a.dt_s > 0.0 for a in acc[1:])
    assert m.counters.rejected_total == 0 and m.waiting == (0, 0)
    invariant(m)


def test_a_late_twist_never_pairs_with_an_older_pose_after_a_newer_one_was_accepted():
    m = MocapInput(input_params(velocity_source="twist"))
    assert m.on_pose(PoseIn(1.000, "world", (0, 0, 1), LEVEL), 1.0, 1.0) is None          # P1 waits
    assert m.on_pose(PoseIn(1.008, "world", (0, 0, 1), LEVEL), 1.0, 1.0) is None          # P2 waits
    st2 = m.on_twist(TwistIn(1.008, "world", (0.2, 0, 0), (0, 0, 0)), 1.0, 1.0)           # T2 pairs P2
    assert st2.stamp_s == 1.008
    assert m.counters.rejected["unpaired"] == 1                                            # P1 superseded
    assert m.on_twist(TwistIn(1.000, "world", (0.1, 0, 0), (0, 0, 0)), 1.0, 1.0) is None  # T1, late
    assert m.counters.twist_rejected["stale_stamp"] == 1 and m.last is st2
    st3 = m.on_pose(PoseIn(1.016, "world", (0, 0, 1), LEVEL), 1.01, 1.01)
    assert st3 is None and m.on_twist(TwistIn(1.016, "world", (0, 0, 0), (0, 0, 0)), 1.01, 1.01).dt_s > 0
    invariant(m)


def test_the_depth_1_queue_of_before_lost_a_sixth_of_the_poses_at_120_hz():
    """What the old subscription (KEEP_LAST 1) did to the driver's bursts: of two poses published
    microseconds apart, the queue keeps the newest. Hand count: at 120 Hz on a 100 Hz poll every fifth
    poll carries two reports, so 1 pose in 6 is overwritten (16.7 %)."""
    stream = [e for e in driver_stream(120.0, 10.0) if e[0] == "pose"]
    polls = {}
    for e in stream:
        polls.setdefault(e[2], []).append(e)
    kept = sum(1 for es in polls.values())          # depth 1: one pose survives per poll
    assert 1.0 - kept / len(stream) == pytest.approx(1 / 6, abs=0.005)


# --- time: receive clock, stamps, offsets ------------------------------------------------------------
def test_one_future_stamp_cannot_lock_the_input_out():
    """A pose stamped 0.4 s ahead (inside max_stamp_offset_s) is accepted; the real poses after it are
    older by stamp. Once none has been accepted for max_sample_gap_s of receive time the stream is
    re-anchored: recovery within 0.1 s + one sample period. One stamped 100 s ahead is rejected at once."""
    p = input_params(velocity_source="pose_difference")
    m = MocapInput(p)
    t = 0.0
    for k in range(10):
        t = k / 75
        assert m.on_pose(PoseIn(t, "world", (0, 0, 1), LEVEL), t, t) is not None
    assert m.on_pose(PoseIn(t + 100.0, "world", (0, 0, 1), LEVEL), t + 0.001, t + 0.001) is None
    assert m.counters.rejected["stamp_offset"] == 1
    assert m.on_pose(PoseIn(t + 0.4, "world", (0, 0, 1), LEVEL), t + 0.002, t + 0.002) is not None
    back = None
    for k in range(11, 40):
        tk = k / 75
        if m.on_pose(PoseIn(tk, "world", (0, 0, 1), LEVEL), tk, tk) is not None:
            back = tk
            break
    assert back is not None and back - (t + 0.002) <= p.max_sample_gap_s + 1 / 75 + 1e-9
    assert m.counters.reanchored == 1 and m.counters.rejected["stale_stamp"] >= 1
    invariant(m)


def fly_to_hover(core: FlightCore, rate_hz=75.0, offset_s=0.0):
    """A vehicle that follows the reference exactly (perfect tracking), poses and twists stamped on a
    clock ``offset_s`` from the local one; returns the local time after take-off completes."""
    dt = 1.0 / rate_hz
    t, z = 0.0, 0.0
    twist = core.params.input.velocity_source != "pose_difference"

    def sample(t, z):
        cmd = core.on_pose(PoseIn(t + offset_s, "world", (0.0, 0.0, z), LEVEL), t, t)
        if twist:
            cmd = core.on_twist(TwistIn(t + offset_s, "world", (0, 0, 0), (0, 0, 0)), t, t) or cmd
        return cmd
    for _ in range(5):
        sample(t, z)
        t += dt
    ok, why = core.arm(t, t)
    assert ok, why
    assert core.takeoff(t, t)[0]
    while core.state is not FlightState.FLYING:
        cmd = sample(t, z)
        if cmd is not None and cmd.ref_pos_enu is not None:
            z = cmd.ref_pos_enu[2]
        t += dt
        assert t < 30.0
    return t, z


@pytest.mark.parametrize("offset_s", [3.0, -3.0])
def test_a_mocap_clock_3_s_off_is_refused_by_name_or_removed_and_the_failsafe_runs_on_receive_time(offset_s):
    """Before: age = now - stamp clamped at 0, so +3 s fired the failsafe 3 s late and -3 s refused to
    arm ("no motion capture for 3.00 s"). Now: without the estimate the samples are rejected with their
    own reason and the refusal says so; with it, the flight arms, and when the stream stops the stages
    come at their ages after the last sample was *received*, within one watchdog period (10 ms)."""
    core = FlightCore(core_params(velocity_source="twist"))
    for k in range(5):
        core.on_pose(PoseIn(k / 75 + offset_s, "world", (0, 0, 0), LEVEL), k / 75, k / 75)
    ok, why = core.arm(0.07, 0.07)
    assert not ok and "stamps 3.00 s " + ("ahead of" if offset_s > 0 else "behind") in why, why
    assert core.input.counters.rejected["stamp_offset"] == 5

    core = FlightCore(core_params(velocity_source="twist", estimate_stamp_offset=True))
    t, z = fly_to_hover(core, offset_s=offset_s)
    last_rx = core.input.last.rx_s
    p = core.params.supervisor
    onset = {}
    tick = t
    while core.state in AIRBORNE and tick < t + 5.0:
        tick += core.params.watchdog_period_s
        core.tick(tick, tick)
        onset.setdefault(core.supervisor.failsafe, tick)
    for stage, limit in ((Failsafe.LEVEL_HOLD, p.level_after_s), (Failsafe.DESCEND, p.descend_after_s),
                         (Failsafe.MOTORS_OFF, p.motors_off_after_s)):
        err = onset[stage] - last_rx - limit
        assert 0.0 < err <= core.params.watchdog_period_s + 1e-9, (stage, err)


def test_a_backlog_handed_in_as_superseded_is_counted_and_the_newest_wins():
    """A starved controller finds five poses and twists in its KEEP_LAST-5 queues: the node hands in all
    but the newest of each as superseded; they are counted, the newest is accepted."""
    core = FlightCore(core_params(velocity_source="twist"))
    for k in range(5):                                  # handled at once, on time
        core.on_pose(PoseIn(k / 75, "world", (0, 0, 0), LEVEL), k / 75, k / 75)
        core.on_twist(TwistIn(k / 75, "world", (0, 0, 0), (0, 0, 0)), k / 75, k / 75)
    got = [core.on_pose(PoseIn(k / 75, "world", (0, 0, 0), LEVEL), k / 75, k / 75, k < 10) for k in range(5, 11)]
    got += [core.on_twist(TwistIn(k / 75, "world", (0, 0, 0), (0, 0, 0)), k / 75, k / 75, k < 10) for k in range(5, 11)]
    c = core.input.counters
    assert c.rejected["superseded"] == c.twist_rejected["superseded"] == 5
    assert core.input.last.stamp_s == 10 / 75 and got[-1] is not None and not any(got[:-1])
    invariant(core.input)


# --- implausible values ----------------------------------------------------------------------------
@pytest.mark.parametrize("source", ["twist", "pose_difference"])
def test_finite_but_absurd_samples_never_reach_the_law(source):
    """1e308 used to overflow the control law (EMERGENCY in the air) and, with pose differences, poison
    the velocity filter with NaN until a long gap."""
    core = FlightCore(core_params(velocity_source=source))
    t, z = fly_to_hover(core)
    bad = [PoseIn(t, "world", (1e308, 0.0, z), LEVEL), PoseIn(t + 0.001, "world", (0.0, 0.0, 50.0), LEVEL),
           PoseIn(t + 0.002, "world", (0.5, 0.0, z), LEVEL)]         # a 0.5 m jump in 13 ms
    for b in bad:
        assert core.on_pose(b, t, t) is None
    r = core.input.counters.rejected
    assert r["implausible_position"] == 2 and r["implausible_jump"] == 1
    if source == "twist":
        core.on_pose(PoseIn(t + 0.003, "world", (0.0, 0.0, z), LEVEL), t, t)
        assert core.on_twist(TwistIn(t + 0.003, "world", (1e308, 0, 0), (0, 0, 0)), t, t) is None
        assert core.on_twist(TwistIn(t + 0.003, "world", (0, 0, 0), (0, 0, 1e3)), t, t) is None
        assert core.input.counters.twist_rejected["implausible_speed"] == 1
        assert core.input.counters.twist_rejected["implausible_rate"] == 1
    for k in range(1, 20):
        tk = t + k / 75
        cmd = core.on_pose(PoseIn(tk, "world", (0.0, 0.0, z), LEVEL), tk, tk)
        if source == "twist":
            cmd = core.on_twist(TwistIn(tk, "world", (0, 0, 0), (0, 0, 0)), tk, tk)
        assert cmd is not None and cmd.source == "control"
        assert all(math.isfinite(v) for v in (cmd.thrust_n, *cmd.torque_flu, *core.input.last.vel_enu))
    assert core.state is FlightState.FLYING
    invariant(core.input)


# --- no twist topic ------------------------------------------------------------------------------------
def test_a_pose_only_server_is_named_in_the_refusal_or_flown_with_pose_differences():
    stream = driver_stream(120.0, 0.5, z=0.0, stream_velocity=False)
    core = FlightCore(core_params(velocity_source="twist"))
    for _, msg, rx in stream:
        core.on_pose(msg, rx, rx)
    rx = stream[-1][2]
    ok, why = core.arm(rx, rx)
    assert not ok and "no twist" in why and "pose_difference or auto" in why, why
    assert core.input.waiting[0] > 0
    core = FlightCore(core_params(velocity_source="auto"))
    for _, msg, rx in stream:
        core.on_pose(msg, rx, rx)
    assert core.input.source == "pose_difference" and core.arm(rx, rx)[0]


def test_auto_takes_the_twist_once_one_arrives_and_keeps_its_choice_while_armed():
    core = FlightCore(core_params(velocity_source="auto"))
    core.on_pose(PoseIn(0.0, "world", (0, 0, 0), LEVEL), 0.0, 0.0)
    assert core.input.source == "pose_difference" and core.arm(0.0, 0.0)[0]
    core.on_pose(PoseIn(0.01, "world", (0, 0, 0), LEVEL), 0.01, 0.01)
    core.on_twist(TwistIn(0.01, "world", (0, 0, 0), (0, 0, 0)), 0.01, 0.01)
    assert core.input.source == "pose_difference"                  # armed: kept
    core.disarm(0.02)
    core.on_twist(TwistIn(0.02, "world", (0, 0, 0), (0, 0, 0)), 0.02, 0.02)
    assert core.input.source == "twist"
    assert core.input.counters.twist_rejected["unused"] == 2


# --- property-based: adversarial streams through the flight core -------------------------------------
N_PER_EXAMPLE = 2000
EXAMPLES = 50                      # 50 x 2000 = 10^5 samples per mode
FAULTS = ("nan", "inf", "huge", "jump", "frame", "quat", "repeat", "old", "future_small", "future_big",
          "twist_only", "no_twist", "silence", "clock_step")


def adversarial_run(mode, source, seed, fault_p, faults):
    """A hovering vehicle (perfect tracking of the reference) whose stream is corrupted at random;
    returns the core and the counts of what was sent."""
    core = FlightCore(core_params(mode, velocity_source=source))
    t, z = fly_to_hover(core)
    rng = random.Random(seed)
    sup, lim = core.params.supervisor, core.params.supervisor.torque_max_nm
    twist = source == "twist"
    period = 1 / 75
    good_since = None
    last_good_state = t
    sent = 0
    stamp_shift = 0.0
    for i in range(N_PER_EXAMPLE):
        t += period
        fault = rng.choice(faults) if rng.random() < fault_p else None
        if fault == "silence":
            # no samples for up to 0.4 s: only watchdog ticks (LEVEL_HOLD, maybe DESCEND)
            end = t + rng.uniform(0.0, 0.4)
            while t < end:
                cmd = core.tick(t, t)
                if cmd is not None:
                    assert math.isfinite(cmd.thrust_n)
                t += core.params.watchdog_period_s
            good_since = None
            continue
        if fault == "clock_step":      # the stamp clock steps (within max_stamp_offset_s of the local one)
            stamp_shift = rng.uniform(-0.4, 0.4)
        stamp = t + stamp_shift
        pos = (rng.gauss(0, 0.002), rng.gauss(0, 0.002), z)
        q, frame, vel, w = LEVEL, "world", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        if fault == "nan":
            pos = (math.nan, 0.0, z)
        elif fault == "inf":
            vel = (math.inf, 0.0, 0.0)
        elif fault == "huge":
            pos, vel, w = (rng.choice([1e308, -1e308, 1e30]), 0.0, z), (1e308, 0, 0), (0, 1e308, 0)
        elif fault == "jump":
            pos = (rng.uniform(-5, 5), rng.uniform(-5, 5), z)
        elif fault == "frame":
            frame = "map"
        elif fault == "quat":
            q = (rng.uniform(-2, 2), rng.uniform(-2, 2), 0.0, 0.0)
        elif fault == "repeat":
            stamp = t + stamp_shift - period
        elif fault == "old":
            stamp -= rng.uniform(0.0, 10.0)
        elif fault == "future_small":
            stamp += rng.uniform(0.0, 0.45)
        elif fault == "future_big":
            stamp += rng.uniform(1.0, 1e6)
        cmds = []
        if fault != "twist_only":
            cmds.append(core.on_pose(PoseIn(stamp, frame, pos, q), t, t))
            sent += 1
        if twist and fault != "no_twist":
            cmds.append(core.on_twist(TwistIn(stamp, frame, vel, w), t, t))
        for c in cmds:
            if c is None:
                continue
            assert math.isfinite(c.thrust_n) and all(math.isfinite(v) for v in c.torque_flu)
            if c.state in AIRBORNE:
                assert sup.thrust_min_n <= c.thrust_n <= sup.thrust_max_n
            assert all(abs(v) <= m for v, m in zip(c.torque_flu, lim))
        if fault is None:
            good_since = t if good_since is None else good_since
        else:
            good_since = None
        last = core.input.last
        if last is not None and last.rx_s == t:
            last_good_state = t
        # Recovery: good samples for max_sample_gap_s + 2 periods always end in an accepted sample
        # (re-anchoring after a future stamp, the offset estimate being off, or a step of the clock).
        if good_since is not None and t - good_since > core.params.input.max_sample_gap_s + 2 * period:
            assert last_good_state == t, (fault, t, good_since, core.input.counters)
        invariant(core.input)
    assert core.non_finite_outputs == 0
    return core, sent


@pytest.mark.parametrize("mode,source", [("paper", "twist"), ("paper", "pose_difference"),
                                         ("tracking", "twist"), ("tracking", "pose_difference")])
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True,
          database=None)
@given(seed=st.integers(0, 2 ** 32 - 1), fault_p=st.floats(0.0, 0.5),
       faults=st.lists(st.sampled_from(FAULTS), min_size=1, max_size=len(FAULTS), unique=True))
def test_adversarial_streams_never_crash_never_command_out_of_limits_and_recover(mode, source, seed, fault_p, faults):
    """10^5 samples per mode (50 examples x 2000 at 75 Hz), faults drawn from NaN/inf, 1e308, jumps, wrong
    frame, bad quaternions, repeated, old and future stamps, twists without poses and poses without
    twists, silences of up to 0.4 s and steps of the stamp clock: no exception, every command finite and
    within its limits, every input counted, and recovery to accepted samples within max_sample_gap_s
    (0.1 s, the re-anchoring time) + 2 sample periods once good samples resume. Silences stay below
    descend_after_s + a few periods, so the vehicle stays airborne and the stages are exercised
    (their ages are pinned in the clock-offset test above)."""
    core, sent = adversarial_run(mode, source, seed, fault_p, faults)
    assert sent > 0
