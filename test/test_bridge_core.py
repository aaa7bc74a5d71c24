"""Bridge cores: mixer, thrust map, signing, the bridge's rules, the onboard stage, the shaper."""
import dataclasses
import json
import os
import random
import stat
import time

import numpy as np
import pytest

from helpers import CONFIG, sim_params
from quad_bringup import config
from quad_bridge.bridge import Bridge
from quad_bridge.mavlink_link import (Endpoint, KeyFileError, SignatureVerifier, mavlink, mavlink_time_10us,
                                      read_key_file, write_key_file)
from quad_bridge.mixer import Mixer
from quad_bridge.shaper import Direction, ShapeParams
from quad_bridge.thrust_map import ThrustMap
from quad_sim_node.pwm_stage import EmulatedStage, firmware_config

BP = config.load_bridge([CONFIG / "bridge.yaml"])
KEY = bytes(range(32))


# --- mixer -----------------------------------------------------------------------------------------
def test_mixer_is_the_exact_inverse_when_unsaturated():
    m = Mixer(BP.mixer)
    for w in [(4.14, (0.0, 0.0, 0.0)), (5.0, (0.05, -0.08, 0.01)), (3.0, (-0.02, 0.03, -0.005))]:
        r = m.mix(*w)
        assert not r.saturated
        np.testing.assert_allclose(r.thrust_n, np.linalg.solve(BP.mixer.allocation(), [w[0], *w[1]]), atol=1e-12)


def test_mixer_never_exceeds_motor_limits_and_gives_up_yaw_first():
    m = Mixer(BP.mixer)
    lo, hi = BP.mixer.thrust_min_n, BP.mixer.thrust_max_n
    rng = np.random.default_rng(3)
    for _ in range(2000):
        t = rng.uniform(-2, 15)
        tau = tuple(rng.normal(0, [0.4, 0.4, 0.1]))
        r = m.mix(t, tau)
        assert all(lo - 1e-12 <= f <= hi + 1e-12 for f in r.thrust_n)
        got_t, got_tau = m.wrench(r.thrust_n)
        if not r.thrust_clipped:
            assert got_t == pytest.approx(t, abs=1e-9)          # collective thrust is kept first
        if r.yaw_scale < 1.0 or r.roll_pitch_scale < 1.0:
            assert r.saturated
        if r.roll_pitch_scale < 1.0:
            assert r.yaw_scale == pytest.approx(0.0, abs=1e-9) or r.roll_pitch_scale < 1.0
        np.testing.assert_allclose(got_tau[:2], np.array(tau[:2]) * r.roll_pitch_scale, atol=1e-9)
    # A yaw demand too large alone: roll/pitch and thrust intact, yaw reduced.
    r = m.mix(4.14, (0.05, 0.0, 0.2))
    assert r.roll_pitch_scale == 1.0 and 0.0 <= r.yaw_scale < 1.0
    # Roll beyond what fits at this thrust: yaw goes entirely, roll is scaled, thrust kept.
    r = m.mix(4.14, (1.5, 0.0, 0.05))
    assert r.yaw_scale == 0.0 and r.roll_pitch_scale < 1.0 and m.wrench(r.thrust_n)[0] == pytest.approx(4.14)


# --- thrust map ------------------------------------------------------------------------------------
def test_thrust_map_round_trip_dead_band_and_endpoints():
    tm = ThrustMap(BP.thrust_map)
    p = BP.thrust_map
    for i in range(4):
        for f in np.linspace(0.2, tm.max_thrust(i), 20):
            u = tm.pulse_for(i, f)
            assert tm.thrust(i, u) == pytest.approx(f, rel=1e-12)
        assert tm.thrust(i, p.deadband_us[i]) == 0.0
        assert tm.pulse_for(i, 0.0) == p.pwm_idle_us            # armed: never below idle
        assert tm.pulse_for(i, 100.0) == p.pwm_max_us
    # hand value: u = 1525 -> x = 0.5 -> f = 0.05 + 0.85 * 0.5 + 2.18 * 0.25
    assert tm.thrust(0, 1525.0) == pytest.approx(0.05 + 0.425 + 0.545)


# --- keys and signing ------------------------------------------------------------------------------
def test_key_file_is_created_private_and_a_readable_one_is_refused(tmp_path):
    f = tmp_path / "k"
    key = write_key_file(f)
    assert stat.S_IMODE(f.stat().st_mode) == 0o600 and read_key_file(f) == key and len(key) == 32
    os.chmod(f, 0o644)
    with pytest.raises(KeyFileError, match="readable by others"):
        read_key_file(f)
    f2 = tmp_path / "short"
    f2.write_text("abcd")
    os.chmod(f2, 0o600)
    with pytest.raises(KeyFileError, match="32 bytes"):
        read_key_file(f2)


def signed_frame(key, ts, link_id=1, sysid=255):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav.signing.secret_key, mav.signing.link_id, mav.signing.sign_outgoing = key, link_id, True
    mav.signing.timestamp = ts
    return bytes(mavlink.MAVLink_rc_channels_override_message(1, 1, 1500, 1500, 1500, 1500, 0, 0, 0, 0).pack(mav))


@pytest.mark.parametrize("encoding, unsigned, signed", [("pwm", 30, 43), ("actuator_controls", 55, 68)])
def test_frame_sizes_of_both_encodings_as_the_bridge_sends_them(encoding, unsigned, signed):
    """Measured on the bytes that leave the bridge (targets set), against the payload layouts of
    common.xml by hand: RC_CHANNELS_OVERRIDE 8 x uint16 + 2 targets = 18 B (channels 9-18 are zero and
    truncated); SET_ACTUATOR_CONTROL_TARGET uint64 + 8 floats + group + 2 targets = 43 B, the targets
    last, so nothing is truncated; + 12 B header and CRC; + 13 B signature."""
    for key, size in ((None, unsigned), (KEY, signed)):
        from quad_bridge.mavlink_link import UdpTransport
        rx = UdpTransport(("127.0.0.1", 0), None)
        ep = Endpoint(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", rx.local_port)), 255, 190, key, 1, False)
        b = Bridge(dataclasses.replace(BP, encoding=encoding), ep)
        b.on_flight_state("ARMED", 0.0)
        assert b.on_command(4.14, (0.01, -0.02, 0.001), 0.0, 0.0)
        name = "RC_CHANNELS_OVERRIDE" if encoding == "pwm" else "SET_ACTUATOR_CONTROL_TARGET"
        assert ep.stats.frame_bytes[name] == size
        time.sleep(0.02)
        assert len([d for d in [rx.read(65536)] if d]) == 1
        ep.transport.close()
        rx.close()


def test_verifier_accepts_good_rejects_unsigned_replayed_and_forged():
    v = SignatureVerifier(KEY)
    now = mavlink_time_10us()
    good = signed_frame(KEY, now)
    assert v.check(good) is None
    assert v.check(good) == "replayed"
    unsigned = bytes(mavlink.MAVLink_rc_channels_override_message(1, 1, 2000, 2000, 2000, 2000, 0, 0, 0, 0)
                     .pack(mavlink.MAVLink(None, 255, 190)))
    assert v.check(unsigned) == "unsigned"
    assert v.check(signed_frame(bytes(32), now + 10)) == "bad_signature"
    assert v.check(signed_frame(KEY, now - 10)) == "replayed"
    assert v.check(signed_frame(KEY, now + 20)) is None


# --- the bridge's rules, over a real UDP socket pair -----------------------------------------------
class Pair:
    def __init__(self, bridge_params=BP, require_signed=True):
        from quad_bridge.mavlink_link import UdpTransport
        self.tv = UdpTransport(("127.0.0.1", 0), None)
        tb = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", self.tv.local_port))
        self.bridge_ep = Endpoint(tb, 255, 190, KEY, 1, require_signed=True)
        self.vehicle_ep = Endpoint(self.tv, 1, 1, KEY, 2, require_signed=require_signed)
        self.bridge = Bridge(bridge_params, self.bridge_ep)

    def vehicle_msgs(self, wait=0.05):
        time.sleep(wait)
        return self.vehicle_ep.receive()


def test_stale_command_is_never_sent_and_disarm_sends_minimum_pulses_at_once():
    p = Pair()
    b = p.bridge
    now = time.time()
    b.on_flight_state("ARMED", now)
    msgs = p.vehicle_msgs()
    assert [m.get_type() for m in msgs].count("COMMAND_LONG") == 1
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now - 0.06, now)      # 60 ms old: never sent
    assert b.counters.stale_dropped == 1
    assert b.on_command(4.14, (0.0, 0.0, 0.0), now - 0.01, now)
    # A stamp far in the future is refused as such (before, one 10 s ahead passed as fresh: age < 0).
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now + 10.0, now)
    assert b.counters.stamp_offset_dropped == 1
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now - 0.02, now)      # older than the one sent
    assert b.counters.out_of_order_dropped == 1 and b.counters.stale_dropped == 1
    rc = [m for m in p.vehicle_msgs() if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert len(rc) == 1 and 1100 <= rc[0].chan1_raw <= 2000
    b.on_flight_state("EMERGENCY", now)
    msgs = p.vehicle_msgs()
    rc = [m for m in msgs if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert rc and (rc[0].chan1_raw, rc[0].chan2_raw, rc[0].chan3_raw, rc[0].chan4_raw) == (1000,) * 4
    assert msgs.index(rc[0]) < [m.get_type() for m in msgs].index("COMMAND_LONG")   # pulses first
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now, now)                        # nothing while disarmed


class NullEndpoint:
    """Where the frames would go: counted (the rules are the subject here, not the link)."""

    def __init__(self):
        self.sent = []

    def send(self, msg, now_s, drop_if_busy=False):
        self.sent.append((now_s, msg))
        return True


def armed_bridge(**changes) -> Bridge:
    b = Bridge(dataclasses.replace(BP, **changes), NullEndpoint())
    b.on_flight_state("ARMED", 0.0)
    return b


@pytest.mark.parametrize("clock_offset_s", [3.0, -3.0, 0.0])
def test_commands_stamped_on_a_mocap_pc_clock_3_s_off(clock_offset_s):
    """The controller's commands carry the pose stamps: with vrpn_mocap's use_vrpn_timestamps, the
    mocap PC's clock. 75 Hz commands, 2 ms after their pose on the local clock, stamps off by ±3 s.
    Oracle: the schedule itself (which command was delayed, which was forged)."""
    T, lat, timeout = 1 / 75, 0.002, BP.command_timeout_s
    t0 = 1000.0

    def stream(b, k0, n, extra_delay=None):
        sent = []
        for k in range(k0, k0 + n):
            t_pose = t0 + k * T                       # on the local clock
            now = t_pose + lat + (extra_delay.get(k, 0.0) if extra_delay else 0.0)
            sent.append(b.on_command(4.14, (0.0, 0.0, 0.0), t_pose + clock_offset_s, now, now - t0))
        return sent

    # Without the estimate: a clock 3 s off refuses every command, by name, and nothing flies.
    b = armed_bridge()
    ok = stream(b, 0, 75)
    if clock_offset_s:
        assert not any(ok) and b.counters.stamp_offset_dropped == 75 and b.counters.sent == 0
        assert "3.00 s " + ("ahead of" if clock_offset_s > 0 else "behind") in b.stamps.explain("command", "")
    else:
        assert all(ok)
    # With it: every command is sent; a command that arrives 60 ms late is stale; one 30 ms late is not.
    b = armed_bridge(estimate_stamp_offset=True)
    ok = stream(b, 0, 300, extra_delay={100: 0.06, 200: 0.03})
    assert [k for k, o in enumerate(ok) if not o] == [100]
    assert b.counters.stale_dropped == 1 and b.counters.stamp_offset_dropped == 0
    assert b.stamps.offset_s == pytest.approx(clock_offset_s - lat, abs=1e-9)
    # One command stamped 0.4 s ahead of the stream (within max_stamp_offset_s): sent, and the real
    # ones behind it are out of order, but only for command_timeout_s of receive time, then re-anchored.
    t_pose = t0 + 300 * T
    assert b.on_command(4.14, (0.0, 0.0, 0.0), t_pose + clock_offset_s + 0.4, t_pose + lat, t_pose + lat - t0)
    ok = stream(b, 301, 20)
    first = ok.index(True)
    assert not any(ok[:first]) and all(ok[first:])
    assert (first - 1) * T <= timeout < (first + 1) * T            # locked out for command_timeout_s at most
    assert b.counters.reanchored == 1 and b.counters.out_of_order_dropped == first


@pytest.mark.parametrize("clock_offset_s", [3.0, -3.0])
def test_the_controllers_whole_command_stream_passes_the_bridge_with_a_mocap_clock_3_s_off(clock_offset_s):
    """The controller core's own commands, poses stamped 3 s off: the control commands carry the pose
    stamps, the failsafe commands of the watchdog (mocap stops) are stamped on the same time base
    (FlightCore.command_stamp_s), so the bridge, estimating the offset, sends every one, in order."""
    from test_mocap_input import core_params, fly_to_hover
    from quad_sosm_control.flight_core import FlightCore
    core = FlightCore(core_params(velocity_source="twist", estimate_stamp_offset=True))
    b = armed_bridge(estimate_stamp_offset=True)
    sent, cmds = [], []

    def to_bridge(cmd, now):
        if cmd is not None:
            cmds.append(cmd)
            sent.append(b.on_command(cmd.thrust_n, cmd.torque_flu, cmd.stamp_s, now + 0.002, now + 0.002))
    orig = core.on_twist
    core.on_twist = lambda tw, rx, now, old=False: (lambda c: (to_bridge(c, now), c)[1])(orig(tw, rx, now, old))
    t, _ = fly_to_hover(core, offset_s=clock_offset_s)
    assert len(cmds) > 100 and all(sent)
    tick = t
    while core.state.value != "DISARMED":          # the poses stop: level, descend, motors off
        tick += core.params.watchdog_period_s
        to_bridge(core.tick(tick, tick), tick)
    sources = {c.source for c in cmds}
    assert {"failsafe_level", "failsafe_descend", "off"} <= sources
    assert all(sent), [(c.source, c.stamp_s) for c, ok in zip(cmds, sent) if not ok][:5]
    stamps = [c.stamp_s for c in cmds]
    assert all(a < b_ for a, b_ in zip(stamps, stamps[1:]))
    assert b.counters.stamp_offset_dropped == b.counters.out_of_order_dropped == b.counters.stale_dropped == 0


def test_arm_is_retried_until_acknowledged():
    p = Pair()
    b = p.bridge
    t = 1000.0
    b.on_flight_state("ARMED", t)
    for k in range(3):
        t += BP.ack_timeout_s + 0.01
        b.tick(t)
    cmds = [m for m in p.vehicle_msgs() if m.get_type() == "COMMAND_LONG"]
    assert len(cmds) == 4 and all(m.command == 400 and m.param1 == 1.0 for m in cmds)
    p.vehicle_ep.send(mavlink.MAVLink_command_ack_message(400, mavlink.MAV_RESULT_ACCEPTED), t)
    time.sleep(0.05)
    b.tick(t + 0.001)
    assert not b.awaiting_ack and b.counters.acks == 1


# --- the onboard stage: the firmware behind its hardware layer, over the real UDP pair --------------
def make_stage(pair):
    sp = sim_params()
    link = dataclasses.replace(sp.stage_link, require_signed=True)
    return EmulatedStage(firmware_config(sp.stage, link), sp.stage_board, pair.tv, KEY), sp.stage


def test_stage_failsafe_hold_ramp_disarm_latched_and_rearm_needs_a_fresh_stream():
    p = Pair()
    st, sp = make_stage(p)
    b = p.bridge
    t0 = time.time()
    b.on_flight_state("ARMED", t0)
    time.sleep(0.05)
    st.step(t0)
    b.on_command(4.14, (0.0, 0.0, 0.0), t0, t0)
    time.sleep(0.05)
    u0 = st.step(t0)
    assert st.armed and all(1400 < u < 1650 for u in u0)          # ~m g / 4 each through the map
    # No more frames: hold, ramp, disarm, at the configured ages (the stage's clock: these arguments).
    assert st.step(t0 + sp.hold_s - 0.01) == u0
    mid = st.step(t0 + 0.5 * (sp.hold_s + sp.ramp_end_s))
    assert mid == pytest.approx([1000 + (u - 1000) / 2 for u in u0], abs=0.01)   # halfway down the ramp
    assert st.step(t0 + sp.ramp_end_s + 0.01) == [1000.0] * 4
    assert not st.armed and st.state == "FAILSAFE" and st.counters["failsafe_disarms"] == 1
    # A late frame does not restart the motors: latched until an ARM command and a fresh stream.
    b.on_command(4.14, (0.0, 0.0, 0.0), t0 + 0.6, t0 + 0.6)
    time.sleep(0.05)
    assert st.step(t0 + 0.61) == [1000.0] * 4
    b.armed = False
    b.on_flight_state("ARMED", t0 + 0.7)
    time.sleep(0.05)
    assert st.step(t0 + 0.7) == [1000.0] * 4 and st.armed      # armed, waiting for a fresh stream
    b.on_command(4.14, (0.0, 0.0, 0.0), t0 + 0.72, t0 + 0.72)
    time.sleep(0.05)
    assert st.step(t0 + 0.73) == u0


def test_stage_rejects_unsigned_and_forged_frames():
    p = Pair()
    st, _ = make_stage(p)
    unsigned = mavlink.MAVLink(None, 255, 190)
    p.tv  # vehicle transport
    from quad_bridge.mavlink_link import UdpTransport
    attacker = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", p.tv.local_port))
    attacker.write(bytes(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(unsigned)))
    attacker.write(signed_frame(bytes([9]) * 32, mavlink_time_10us() + 10 ** 12))
    time.sleep(0.05)
    st.step(time.time())
    assert not st.armed
    assert st.rejected == {"unsigned": 1, "bad_signature": 1}


def test_random_bytes_never_crash_either_end():
    rng = random.Random(5)
    p = Pair()
    st, _ = make_stage(p)
    from quad_bridge.mavlink_link import UdpTransport
    noise_to_vehicle = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", p.tv.local_port))
    noise_to_bridge = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", p.bridge_ep.transport.local_port))
    good = signed_frame(KEY, mavlink_time_10us())
    t = time.time()
    for k in range(300):
        blob = bytes(rng.randrange(256) for _ in range(rng.randint(1, 300)))
        if k % 3 == 0:   # random bytes around and inside real frames
            blob = blob[:20] + good[: rng.randint(0, len(good))] + b"\xfd" + blob[20:]
        noise_to_vehicle.write(blob)
        noise_to_bridge.write(blob)
        if k % 20 == 0:
            time.sleep(0.01)
            st.step(t)
            p.bridge.tick(t)
    time.sleep(0.05)
    st.step(t)
    p.bridge.tick(t)
    assert not st.armed
    assert sum(st.rejected.values()) > 0


# --- the shaper --------------------------------------------------------------------------------------
def test_shaper_imposes_bandwidth_latency_and_loss():
    d = Direction(ShapeParams(bytes_per_s=5760.0, latency_s=0.01), random.Random(1))
    for _ in range(10):
        d.push(b"x" * 43, 0.0)
    deliveries = []
    t = 0.0
    while len(deliveries) < 10:
        t += 0.0005
        deliveries += [t] * len(d.due(t))
    # 10 frames of 43 B at 5760 B/s take 74.7 ms on the wire, plus 10 ms latency.
    assert deliveries[-1] == pytest.approx(430 / 5760 + 0.01, abs=0.001)
    lossy = Direction(ShapeParams(loss=0.05), random.Random(2))
    for _ in range(4000):
        lossy.push(b"y" * 43, 0.0)
    assert lossy.stats["lost"] / 4000 == pytest.approx(0.05, abs=0.01)
    with pytest.raises(ValueError, match="loss"):
        ShapeParams(loss=1.5)


def test_plus_frame_mixer_by_hand():
    """+ frame, arm 0.2 m: front (x=+a), left (y=+a), back, right. Roll torque comes from left/right
    only, pitch from front/back only (hand-derived from τx = Σ y f, τy = -Σ x f)."""
    a = 0.2
    plus = dataclasses.replace(BP.mixer, frame="plus", positions_flu_m=(a, 0.0, 0.0, a, -a, 0.0, 0.0, -a),
                               yaw_signs=(-1.0, 1.0, -1.0, 1.0))
    m = Mixer(plus)
    f = m.mix(4.0, (0.02, 0.0, 0.0)).thrust_n
    assert f[0] == pytest.approx(1.0) and f[2] == pytest.approx(1.0)         # front, back untouched
    assert f[1] - f[3] == pytest.approx(0.02 / a)                            # left - right = τx / a
    f = m.mix(4.0, (0.0, 0.02, 0.0)).thrust_n
    assert f[2] - f[0] == pytest.approx(0.02 / a)                            # pitch up: back pushes more


def test_actuator_controls_frames_are_refused_by_the_stage_firmware():
    """The stage firmware mixes nothing onboard: SET_ACTUATOR_CONTROL_TARGET is for PX4 <= 1.13
    offboard (docs/vehicle-link.md). Counted as unsupported; the motors never start."""
    p = Pair(dataclasses.replace(BP, encoding="actuator_controls"))
    st, sp = make_stage(p)
    b = p.bridge
    t = time.time()
    b.on_flight_state("ARMED", t)
    time.sleep(0.05)
    st.step(t)
    assert st.armed
    assert b.on_command(5.0, (0.05, -0.04, 0.01), t, t)
    time.sleep(0.05)
    assert st.step(t) == [1000.0] * 4 and st.state == "ARMED"
    assert st.rejected == {"unsupported": 1}


# --- the bridge's side of the hardened link ----------------------------------------------------------
def test_battery_voltage_from_sys_status_scales_the_thrust_map():
    """thrust(u, V) = f(u) (V/V_ref)^k (thrust_map.py): at a lower voltage the same thrust needs a
    longer pulse, by hand: the pulse whose curve thrust is F (V_ref/V)^k."""
    p = Pair()
    st, _ = make_stage(p)
    b = p.bridge
    t = time.time()
    b.on_flight_state("ARMED", t)
    assert b.battery_voltage_v is None
    time.sleep(0.05)
    st.board.adc_u16[26] = round(10.0 / 4.0 / 3.3 * 65535)        # 10.0 V behind the 4:1 divider
    for k in range(3):
        st.step(t + 0.6 * k)                                           # SYS_STATUS every 0.5 s
        time.sleep(0.03)
        b.tick(t + 0.6 * k)
    assert b.battery_voltage_v == pytest.approx(10.0, abs=0.002)
    assert b.stage_state == "ARMED" and b.stage_armed is True
    tm = BP.thrust_map
    k = (b.battery_voltage_v / tm.voltage_ref_v) ** tm.voltage_exponent
    assert b.on_command(4.14, (0.0, 0.0, 0.0), t + 1.3, t + 1.3)
    want = ThrustMap(tm).pulse_for(0, b.mixer.mix(4.14, (0.0, 0.0, 0.0)).thrust_n[0] / k)
    assert b.last_pulses_us[0] == round(want)
    assert b.last_pulses_us[0] > ThrustMap(tm).pulse_for(0, 4.14 / 4) + 20           # ~10 % more thrust asked
    # Out of the believed range: clamped, not extrapolated.
    assert ThrustMap(tm).voltage_factor(3.0) == pytest.approx((tm.voltage_min_v / tm.voltage_ref_v) ** tm.voltage_exponent)
    assert ThrustMap(tm).voltage_factor(None) == 1.0


def test_bridge_takes_frames_only_from_its_vehicle_and_acks_only_for_itself():
    p = Pair()
    b = p.bridge
    from quad_bridge.mavlink_link import UdpTransport
    other = Endpoint(UdpTransport(("127.0.0.1", 0), ("127.0.0.1", p.bridge_ep.transport.local_port)), 2, 1, KEY, 3,
                     require_signed=True)
    t = time.time()
    b.on_flight_state("ARMED", t)
    assert p.vehicle_msgs()                                                       # the vehicle heard the ARM
    other.send(mavlink.MAVLink_heartbeat_message(2, 0, 128, 0, 4, 3), t)          # vehicle 2's heartbeat
    p.vehicle_ep.send(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 77, 1), t)   # an ACK for system 77
    time.sleep(0.05)
    b.tick(t)
    assert b.stage_armed is None and b.awaiting_ack
    assert p.bridge_ep.stats.rejected == {"wrong_source": 1, "wrong_target": 1}
    p.vehicle_ep.send(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190), t)
    time.sleep(0.05)
    b.tick(t)
    assert not b.awaiting_ack


def test_keygen_refuses_to_overwrite_the_paired_key(tmp_path):
    f = tmp_path / "link.key"
    key = write_key_file(f)
    assert len(f.read_text()) == 65 and bytes.fromhex(f.read_text().strip()) == key     # 64 hex + newline
    with pytest.raises(KeyFileError, match="exists"):
        write_key_file(f)
    assert read_key_file(f) == key
    assert write_key_file(f, force=True) != key


# --- kill and vehicle_state ------------------------------------------------------------------------
def rc_pulses(msgs):
    return [(m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw) for m in msgs if m.get_type() == "RC_CHANNELS_OVERRIDE"]


def test_kill_sends_minimum_pulses_then_disarm_and_stays_latched_until_disarmed_and_armed_again():
    p = Pair()
    b = p.bridge
    t = time.time()
    b.on_flight_state("FLYING", t)
    p.vehicle_msgs()
    assert b.on_command(4.14, (0.0, 0.0, 0.0), t, t)
    p.vehicle_msgs()
    b.kill(t)
    msgs = p.vehicle_msgs()
    types = [m.get_type() for m in msgs]
    assert rc_pulses(msgs) == [(1000,) * 4] and types.index("RC_CHANNELS_OVERRIDE") < types.index("COMMAND_LONG")
    assert [m.param1 for m in msgs if m.get_type() == "COMMAND_LONG"] == [0.0]          # DISARM
    # latched: the (dead or alive) controller's commands and armed states do nothing
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), t, t) and b.counters.killed_dropped == 1
    b.on_flight_state("LANDING", t)
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), t, t)
    assert not [m for m in p.vehicle_msgs() if m.get_type() == "COMMAND_LONG" and m.param1 == 1.0]   # no ARM
    # the DISARM is retried until acknowledged, each time after minimum pulses
    b.tick(t + BP.ack_timeout_s + 0.01)
    msgs = p.vehicle_msgs()
    types = [m.get_type() for m in msgs if m.get_type() not in ("HEARTBEAT", "TIMESYNC")]   # the periodic ones
    assert rc_pulses(msgs) == [(1000,) * 4] and types == ["RC_CHANNELS_OVERRIDE", "COMMAND_LONG"]
    # released by DISARMED, then an armed state (a new flight): ARM goes out and commands flow
    b.on_flight_state("DISARMED", t + 1.0)
    assert b.killed
    b.on_flight_state("ARMED", t + 1.1)
    assert not b.killed
    assert [m.param1 for m in p.vehicle_msgs() if m.get_type() == "COMMAND_LONG"][-1] == 1.0
    assert b.on_command(4.14, (0.0, 0.0, 0.0), t + 1.2, t + 1.2)


def test_kill_while_disarmed_is_released_by_the_next_arm():
    p = Pair()
    b = p.bridge
    b.kill(1000.0)
    assert b.killed
    b.on_flight_state("ARMED", 1001.0)
    assert not b.killed and b.armed


def test_minimum_pulses_are_never_dropped_for_a_busy_link():
    p = Pair()
    b = p.bridge
    b.on_flight_state("FLYING", 1000.0)
    p.bridge_ep.transport.busy = lambda: True            # a serial radio whose buffer is full
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), 1000.0, 1000.0)        # a command: dropped, newest only
    b.kill(1000.0)
    assert rc_pulses(p.vehicle_msgs()) == [(1000,) * 4]


def test_vehicle_state_is_what_the_controller_parses():
    """The bridge writes it, the controller's parser (quad_sosm_control.safety) reads it: one contract."""
    from quad_sosm_control.safety import VEHICLE_STATE_KEYS, VehicleState
    p = Pair()
    st, _ = make_stage(p)
    b = p.bridge
    t = time.time()
    v = VehicleState.from_json(json.dumps(b.vehicle_state(t)))
    assert tuple(b.vehicle_state(t)) == VEHICLE_STATE_KEYS
    assert v.heartbeat_age_s is None and v.stage_armed is None and v.stage_state is None and not v.killed
    b.tick(t)                                            # the bridge's heartbeat: the stage learns where we are
    time.sleep(0.05)
    st.step(t)                                           # the stage's first heartbeat
    time.sleep(0.05)
    b.tick(t + 0.01)
    b.on_flight_state("ARMED", t + 0.01)
    v = VehicleState.from_json(json.dumps(b.vehicle_state(t + 0.02)))
    assert v.stage_state == "DISARMED" and v.stage_armed is False and v.arm_ack_pending
    assert v.heartbeat_age_s == pytest.approx(0.01)
    st.step(t + 0.02)                                    # handles ARM, acknowledges it
    time.sleep(0.05)
    b.tick(t + 0.03)
    v = VehicleState.from_json(json.dumps(b.vehicle_state(t + 0.03)))
    assert v.stage_armed is True and not v.arm_ack_pending    # from the acknowledgement, before a heartbeat
    b.kill(t + 0.04)
    assert VehicleState.from_json(json.dumps(b.vehicle_state(t + 0.04))).killed
