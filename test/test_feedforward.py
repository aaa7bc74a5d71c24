"""The reference's jerk and snap and what they feed forward (Ω_d, Ω̇_d), and the reference profiles that
keep the acceleration continuous: each against finite differences or a closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quad_sosm_control import flatness
from quad_sosm_control import quaternion as qt
from quad_sosm_control.setpoints import Circle as NodeCircle
from quad_sosm_control.setpoints import Hold, Ramp, Sampled, SmoothRamp, pose_setpoint
from quad_sosm_control.trajectories import Circle, FigureEight, PhaseInOut

G = 9.81


def fd(f, t, h=1e-4):
    return (np.asarray(f(t + h)) - np.asarray(f(t - h))) / (2 * h)


@pytest.mark.parametrize("traj", [Circle((0.0, 0.0, 1.0), 0.5, 1.0, 1.0, climb_mps=0.2),
                                  FigureEight((0.0, 0.0, 1.0), 0.75, 0.2, 5.0)])
@pytest.mark.parametrize("t", [0.3, 0.9, 2.7, 7.1])
def test_snap_is_the_derivative_of_the_jerk(traj, t):
    assert np.allclose(traj.at(t).snap_enu, fd(lambda s: traj.at(s).jerk_enu, t), atol=5e-4)


def _construction_along(traj, construction):
    def q(t):
        p = traj.at(t)
        return flatness.CONSTRUCTIONS[construction]((p.acc_enu[0], p.acc_enu[1], p.acc_enu[2] + G), 0.0)[0]

    def w(t):
        p = traj.at(t)
        return flatness.body_rate_feedforward((p.acc_enu[0], p.acc_enu[1], p.acc_enu[2] + G), p.jerk_enu, 0.0, 0.0,
                                              construction=construction)
    return q, w


@pytest.mark.parametrize("construction", ["heading", "tilt_yaw"])
@pytest.mark.parametrize("t", [1.3, 2.2, 3.9])
def test_body_acceleration_is_the_derivative_of_the_body_rate(construction, t):
    """Ω̇_d from the map's second difference against the time derivative of Ω_d along a 1 Hz circle."""
    traj = Circle((0.0, 0.0, 1.0), 0.5, 1.0, 1.0)
    _, w = _construction_along(traj, construction)
    p = traj.at(t)
    wdot = flatness.body_acceleration_feedforward((p.acc_enu[0], p.acc_enu[1], p.acc_enu[2] + G), p.jerk_enu,
                                                  p.snap_enu, 0.0, 0.0, construction=construction)
    assert np.allclose(wdot, fd(w, t, 1e-5), atol=1e-3)
    assert np.linalg.norm(wdot) > 1.0                       # a real angular acceleration, not zero by accident


def test_tilt_yaw_construction_points_the_thrust_and_keeps_the_yaw_of_a_level_body():
    q, axes = flatness.attitude_tilt_yaw((1.0, -2.0, 6.0), 0.7)
    z = np.array([1.0, -2.0, 6.0]) / np.linalg.norm([1.0, -2.0, 6.0])
    assert np.allclose(qt.rotate(q, (0.0, 0.0, 1.0)), z, atol=1e-12) and np.allclose(axes[2], z, atol=1e-12)
    q, _ = flatness.attitude_tilt_yaw((0.0, 0.0, G), 0.7)
    assert np.allclose(q, (math.cos(0.35), 0.0, 0.0, math.sin(0.35)), atol=1e-12)


def test_on_a_fast_circle_tilt_yaw_needs_no_yaw_torque_and_the_heading_construction_does():
    """1 Hz circle of 0.5 m after the ramp-in: the tilt-then-yaw frame turns about its z axis at the constant
    −ω(1 − cos θ) (θ the tilt: cos θ = g/|a_c|), so Ω̇_z = 0; the heading construction swings its body yaw
    rate by more than 10 rad/s (docs/tracking-mode.md: 0.45 N·m of yaw torque on the paper's vehicle)."""
    traj = Circle((0.0, 0.0, 1.0), 0.5, 1.0, 1.0)
    omega = 2 * math.pi
    ts = np.arange(1.1, 2.0, 0.05)
    _, w_ty = _construction_along(traj, "tilt_yaw")
    _, w_hd = _construction_along(traj, "heading")
    cos_tilt = G / math.hypot(0.5 * omega * omega, G)
    for t in ts:
        assert w_ty(t)[2] == pytest.approx(-omega * (1 - cos_tilt), abs=1e-5)
    swing = [w_hd(t)[2] for t in ts]
    assert max(swing) - min(swing) > 10.0


def test_phase_in_out_starts_and_ends_at_rest_and_covers_its_angle():
    ph = PhaseInOut(2 * math.pi / 12.0, 6.0, 2 * math.pi)
    assert ph.duration_s == pytest.approx(18.0)          # ramps of 6 s each cover π/2, the rest at ω
    assert ph.derivatives(0.0)[1:] == (0.0, 0.0, 0.0, 0.0)
    assert ph.derivatives(18.0) == (2 * math.pi, 0.0, 0.0, 0.0, 0.0)
    for t in (0.7, 5.9, 6.1, 11.0, 12.5, 17.3):
        d = ph.derivatives(t)
        assert np.allclose(d[1:], fd(lambda s: ph.derivatives(s)[:4], t, 1e-6), atol=1e-6)
    # a short total angle shrinks the ramps to half of it each, no cruise
    short = PhaseInOut(1.0, 10.0, 2.0)
    assert short.duration_s == pytest.approx(4.0) and short.derivatives(2.0)[1] == pytest.approx(1.0)


def test_node_circle_has_continuous_acceleration_and_its_derivatives():
    c = NodeCircle((0.0, 0.0, 1.0), 0.5, 12.0, 1.0)
    assert c.duration_s == pytest.approx(18.0)
    start, end = c.at(0.0), c.at(c.duration_s)
    assert start.vel_enu == pytest.approx((0.0, 0.0, 0.0)) and end.vel_enu == pytest.approx((0.0, 0.0, 0.0))
    assert end.done and not c.at(17.9).done
    for t in (0.5, 4.0, 9.0, 15.0, 17.5):
        p = c.at(t)
        assert np.allclose(p.vel_enu, fd(lambda s: c.at(s).pos_enu, t), atol=1e-7)
        assert np.allclose(p.acc_enu, fd(lambda s: c.at(s).vel_enu, t), atol=1e-7)
        assert np.allclose(p.jerk_enu, fd(lambda s: c.at(s).acc_enu, t), atol=1e-7)
        assert np.allclose(p.snap_enu, fd(lambda s: c.at(s).jerk_enu, t), atol=1e-6)
    for t in (0.0, 6.0, 12.0, 18.0):                 # where the rate ramps meet: acceleration continuous
        assert np.allclose(c.at(t - 1e-7).acc_enu, c.at(t + 1e-7).acc_enu, atol=1e-6)


def test_smooth_take_off_profile_peaks_at_its_acceleration_and_arrives_at_rest():
    """1 m at 0.5 m/s with 1 m/s²: smootherstep speed ramps of T_a = 15 v/(8 a) = 0.9375 s, each covering
    v T_a/2; the acceleration is continuous and peaks at a at T_a/2 (and −a symmetric at the end)."""
    r = SmoothRamp((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5, 1.0)
    ta = 15 * 0.5 / 8
    assert r.duration_s == pytest.approx(2 * ta + (1.0 - 0.5 * ta) / 0.5)
    ts = np.linspace(0.0, r.duration_s, 4001)
    acc = np.array([r.at(t).acc_enu[2] for t in ts])
    assert acc.max() == pytest.approx(1.0, abs=1e-6) and acc.min() == pytest.approx(-1.0, abs=1e-6)
    assert np.abs(np.diff(acc)).max() < 0.01                  # continuous: no jump between samples 0.7 ms apart
    assert r.at(r.duration_s).pos_enu == (0.0, 0.0, 1.0) and r.at(r.duration_s).done
    for t in (0.3, 1.2, 2.5, r.duration_s - 0.2):
        p = r.at(t)
        assert p.vel_enu[2] == pytest.approx(fd(lambda s: r.at(s).pos_enu, t, 1e-6)[2], abs=1e-7)
        assert p.jerk_enu[2] == pytest.approx(fd(lambda s: r.at(s).acc_enu, t, 1e-6)[2], abs=1e-5)
        assert p.snap_enu[2] == pytest.approx(fd(lambda s: r.at(s).jerk_enu, t, 1e-6)[2], abs=1e-4)
    # the constant-speed ramp it replaces starts and stops dead
    old = Ramp((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.5)
    assert old.at(1e-9).vel_enu[2] == 0.5 and old.at(2.0).vel_enu[2] == 0.0
    # too short to reach the speed: v = √(8 a d / 15), no cruise
    short = SmoothRamp((0.0, 0.0, 1.0), (0.0, 0.0, 0.9), 0.5, 1.0)
    assert max(abs(short.at(t).vel_enu[2]) for t in np.linspace(0, short.duration_s, 501)) == pytest.approx(
        math.sqrt(8 * 1.0 * 0.1 / 15), rel=1e-4)


def test_sampled_trajectories_give_the_derivatives_of_their_interpolant():
    """A quintic (per axis) is reproduced exactly by the quintic Hermite from its own values, velocities
    and accelerations at the knots, with its jerk and snap; the cubic Hermite gives the derivatives of its
    cubic (acceleration linear, jerk constant on each interval)."""
    c = [(0.3, -0.2, 0.5, 0.1, -0.05, 0.02), (1.0, 0.0, -0.3, 0.2, 0.0, -0.01), (1.0, 0.1, 0.0, 0.0, 0.03, 0.0)]

    def poly(t, k):
        return tuple(sum(a[i] * math.factorial(i) / math.factorial(i - k) * t ** (i - k) for i in range(k, 6))
                     for a in c)
    times = [0.0, 0.7, 1.5, 2.0]
    s = Sampled(times, [poly(t, 0) for t in times], [poly(t, 1) for t in times], [poly(t, 2) for t in times])
    for t in (0.2, 0.9, 1.77):
        p = s.at(t)
        for k, got in enumerate((p.pos_enu, p.vel_enu, p.acc_enu, p.jerk_enu, p.snap_enu)):
            assert np.allclose(got, poly(t, k), atol=1e-10), k
    cubic = Sampled(times, [poly(t, 0) for t in times], [poly(t, 1) for t in times])
    for t in (0.2, 0.9, 1.77):
        p = cubic.at(t)
        assert np.allclose(p.vel_enu, fd(lambda x: cubic.at(x).pos_enu, t, 1e-6), atol=1e-8)
        assert np.allclose(p.acc_enu, fd(lambda x: cubic.at(x).vel_enu, t, 1e-6), atol=1e-7)
        assert np.allclose(p.jerk_enu, fd(lambda x: cubic.at(x).acc_enu, t, 1e-6), atol=1e-6)
        assert p.snap_enu == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        Sampled(times, [poly(t, 0) for t in times], None, [poly(t, 2) for t in times])


def test_a_pose_setpoint_is_held_at_once_or_flown_to_smoothly():
    import dataclasses
    from quad_bringup import config
    from helpers import CONFIG
    tp = config.load_controller([CONFIG / "controller_tracking_75hz.yaml"]).trajectory
    assert tp.setpoint_profile == "step" and isinstance(pose_setpoint(tp, (0.0, 0.0, 1.0), (1.0, 0.0, 1.0)), Hold)
    smooth = dataclasses.replace(tp, setpoint_profile="smooth", setpoint_speed_mps=1.0, setpoint_accel_mps2=2.0)
    src = pose_setpoint(smooth, (0.0, 0.0, 1.0), (1.0, 0.0, 1.0))
    assert isinstance(src, SmoothRamp) and src.at(0.0).pos_enu == (0.0, 0.0, 1.0)
    ts = np.linspace(0.0, src.duration_s, 2001)
    assert max(abs(src.at(t).acc_enu[0]) for t in ts) == pytest.approx(2.0, abs=1e-4)
    assert max(src.at(t).vel_enu[0] for t in ts) == pytest.approx(1.0, abs=1e-9)
    assert src.at(src.duration_s).pos_enu == (1.0, 0.0, 1.0) and src.at(src.duration_s).done
    assert isinstance(pose_setpoint(smooth, (1.0, 0.0, 1.0), (1.0, 0.0, 1.0)), Hold)   # already there
