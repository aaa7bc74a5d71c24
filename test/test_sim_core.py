"""Simulator cores: motors, motion-capture sensor model, the composed simulator."""
import dataclasses
import math
import statistics

import numpy as np
import pytest

from helpers import sim_params
from quad_common.config import ConfigError
from quad_sim_node.motors import MotorParams, MotorSet, x_frame_positions
from quad_sim_node.mocap import MocapSensor
from quad_sim_node.rigid_body import PlantState
from quad_sim_node.simulator import Simulator

MOT = MotorParams(model="motors", positions_flu_m=x_frame_positions(0.225), yaw_signs=(-1.0, -1.0, 1.0, 1.0),
                  yaw_moment_coeff_m=0.016, thrust_max_n=3.105, thrust_min_n=0.0, time_constant_s=0.03)


def test_x_frame_allocation_by_hand():
    a = 0.225 / math.sqrt(2)
    # Motor 1 front-right (x=+a, y=-a) alone: T = f, τx = y f = -a f, τy = -x f = -a f, τz = -k_m f.
    ms = MotorSet(MOT)
    ms.thrust_n = [1.0, 0.0, 0.0, 0.0]
    t, tau = ms.wrench()
    assert t == pytest.approx(1.0) and tau == pytest.approx((-a, -a, -0.016))


def test_mixer_inverts_the_allocation_when_unsaturated():
    ms = MotorSet(MOT)
    for w in [(4.14, (0.0, 0.0, 0.0)), (5.0, (0.1, -0.2, 0.02)), (3.0, (-0.05, 0.05, -0.01))]:
        ms.thrust_n = ms.wrench_to_motor_commands(*w)
        t, tau = ms.wrench()
        assert t == pytest.approx(w[0]) and tau == pytest.approx(w[1], abs=1e-12)


def test_saturated_command_is_not_what_the_plant_gets():
    ms = MotorSet(MOT)
    cmd = ms.wrench_to_motor_commands(12.0, (0.8, 0.0, 0.0))
    assert max(cmd) == MOT.thrust_max_n and min(cmd) >= 0.0
    ms.thrust_n = cmd
    t, tau = ms.wrench()
    assert t < 12.0 and tau[0] < 0.8


def test_motor_lag_is_first_order():
    ms = MotorSet(MOT)
    ms.set_commands([2.0] * 4)
    for _ in range(30):
        ms.step(0.001)
    # f(t) = f_cmd (1 - exp(-t/τ)) at t = τ = 30 ms
    assert ms.thrust_n[0] == pytest.approx(2.0 * (1 - math.exp(-1.0)), rel=1e-12)


def test_motor_params_validation():
    with pytest.raises(ConfigError, match="yaw_signs"):
        dataclasses.replace(MOT, yaw_signs=(1.0, 1.0, 1.0))
    with pytest.raises(ConfigError, match="singular"):
        dataclasses.replace(MOT, yaw_signs=(1.0, 1.0, 1.0, 1.0))


def run_sensor(p, seconds, state=None):
    s = MocapSensor(p)
    st = state or PlantState((1.0, 2.0, 3.0), (0.1, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.5))
    out, t = [], 0.0
    while t < seconds:
        if s.due(t):
            s.capture(t, st)
        out += s.released(t)
        t = round(t + 0.001, 9)
    return s, out


def test_mocap_rate_latency_and_order():
    p = dataclasses.replace(sim_params().mocap, driver_poll_hz=0.0)       # the sensor alone, no driver poll
    s, out = run_sensor(dataclasses.replace(p, jitter_s=0.002), 2.0)
    stamps = [o.stamp_s for o in out]
    assert len(out) == pytest.approx(2.0 * 75, abs=2)
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    rel = [o.release_s for o in out]
    assert all(b >= a for a, b in zip(rel, rel[1:]))                 # never out of order
    lat = [o.release_s - o.stamp_s for o in out]
    assert min(lat) >= 0.010 - 1e-12 and max(lat) <= 0.010 + 3 * 0.002 + 1e-9
    assert statistics.mean(np.diff(stamps)) == pytest.approx(1 / 75, rel=0.02)


@pytest.mark.parametrize("rate_hz", [75.0, 120.0, 240.0])
def test_the_driver_publishes_at_its_100_hz_poll_in_bursts_with_its_own_stamps(rate_hz):
    """vrpn_mocap (src/client.cpp): a 100 Hz wall timer runs connection->mainloop(), which hands over every
    pending report at once; each message is stamped with the driver's clock when it is handled
    (src/tracker.cpp GetTimestamp). Hand-derived: a sample reaches the driver 10 ms after capture, so it is
    published at the first 10 ms instant at or after capture + 10 ms; messages of one poll are
    driver_message_spacing_s apart, pose before twist of each report."""
    p = dataclasses.replace(sim_params().mocap, rate_hz=rate_hz, jitter_s=0.0)
    _, out = run_sensor(p, 2.0)
    assert len(out) == pytest.approx(2.0 * rate_hz, abs=8)        # less the ~20 ms still on their way
    sp = p.driver_message_spacing_s
    bursts = {}
    for o in out:
        expect = math.ceil((o.stamp_s + p.latency_s) * 100 - 1e-9) / 100
        assert o.release_s == pytest.approx(expect, abs=1e-12)
        bursts.setdefault(o.release_s, []).append(o)
    for t, b in bursts.items():
        for i, o in enumerate(b):
            assert o.pose_stamp_s == pytest.approx(t + 2 * i * sp, abs=1e-12)
            assert o.twist_stamp_s == pytest.approx(t + (2 * i + 1) * sp, abs=1e-12)
    sizes = [len(b) for b in bursts.values()]
    # 75 Hz: never two reports in one poll; 120 Hz: every fifth poll has two; 240 Hz: two or three per poll
    assert max(sizes) == {75.0: 1, 120.0: 2, 240.0: 3}[rate_hz]
    if rate_hz == 120.0:
        assert sizes.count(2) / len(sizes) == pytest.approx(0.2, abs=0.02)


def test_server_stamps_are_capture_times_on_the_mocap_pcs_clock():
    p = dataclasses.replace(sim_params().mocap, stamps="server", server_clock_offset_s=-3.0, jitter_s=0.0)
    _, out = run_sensor(p, 0.5)
    assert out and all(o.pose_stamp_s == o.twist_stamp_s == pytest.approx(o.stamp_s - 3.0, abs=1e-12) for o in out)


def test_the_angular_velocity_is_published_in_the_world_frame():
    """A body rate of 0.5 rad/s about body x, the body yawed 90°: in the world frame it is about world y."""
    p = dataclasses.replace(sim_params().mocap, angular_velocity_noise_rps=0.0)
    c = math.sqrt(0.5)
    st = PlantState((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (c, 0.0, 0.0, c), (0.5, 0.0, 0.0))
    _, out = run_sensor(p, 0.2, st)
    assert out and all(o.omega == pytest.approx((0.0, 0.5, 0.0), abs=1e-12) for o in out)


def test_mocap_noise_has_the_configured_deviation_and_is_seeded():
    p = dataclasses.replace(sim_params().mocap, position_noise_m=0.001, jitter_s=0.0)
    _, a = run_sensor(p, 20.0)
    _, b = run_sensor(p, 20.0)
    assert [o.pos_w for o in a] == [o.pos_w for o in b]
    x = np.array([o.pos_w[0] for o in a]) - 1.0
    assert np.std(x) == pytest.approx(0.001, rel=0.1)   # 1500 samples: ~2 % standard error


def test_mocap_dropouts_and_outage():
    p = dataclasses.replace(sim_params().mocap, dropout_probability=0.2, outage_start_s=1.0, outage_duration_s=0.5)
    s, out = run_sensor(p, 3.0)
    assert not [o for o in out if 1.0 <= o.stamp_s < 1.5]
    n = 3.0 * 75
    assert s.dropped == pytest.approx(0.5 * 75 + 0.2 * (n - 0.5 * 75), rel=0.25)


def test_mocap_angular_velocity_frame():
    yaw90 = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    st = PlantState((0, 0, 1), (0, 0, 0), yaw90, (1.0, 0.0, 0.0))
    p = dataclasses.replace(sim_params().mocap, angular_velocity_noise_rps=0.0, jitter_s=0.0)
    _, body = run_sensor(dataclasses.replace(p, twist_angular_frame="body"), 0.1, st)
    _, world = run_sensor(dataclasses.replace(p, twist_angular_frame="world"), 0.1, st)
    assert body[0].omega == pytest.approx((1.0, 0.0, 0.0))
    assert world[0].omega == pytest.approx((0.0, 1.0, 0.0))    # body x points to world y at yaw 90°


def test_simulator_hover_with_motors_and_stale_command_stops_them():
    p = sim_params()
    sim = Simulator(p, PlantState((0, 0, 1.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
    hover = p.vehicle.hover_thrust_n
    sim.motors.thrust_n = [hover / 4] * 4
    for k in range(100):
        sim.set_wrench(hover, (0.0, 0.0, 0.0))
        sim.advance_to((k + 1) * 0.01)
    assert sim.state.pos_w[2] == pytest.approx(1.0, abs=1e-9)
    # No command for longer than command_timeout_s: the motors stop and it falls.
    sim.advance_to(sim.t_s + 0.5)
    assert sim.motors.command_n == [0.0] * 4 and sim.state.pos_w[2] < 0.95
    assert sim.stale_command_steps > 0


def test_simulator_applies_the_disturbance_force():
    p = sim_params()
    p = dataclasses.replace(p, disturbances=dataclasses.replace(p.disturbances, force_w_n=(0.422, 0.0, 0.0)),
                            motors=dataclasses.replace(p.motors, model="ideal"))
    sim = Simulator(p, PlantState((0, 0, 5.0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)))
    for k in range(100):
        sim.set_wrench(p.vehicle.hover_thrust_n, (0.0, 0.0, 0.0))
        sim.advance_to((k + 1) * 0.01)
    assert sim.state.vel_w[0] == pytest.approx(1.0, rel=1e-6)      # 1 N/kg for 1 s


def test_sim_start_must_be_on_the_ground():
    with pytest.raises(ConfigError, match="start_pos_enu_m"):
        dataclasses.replace(sim_params(), start_pos_enu_m=(0.0, 0.0, 1.0))
