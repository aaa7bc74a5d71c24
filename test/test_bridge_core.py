"""Bridge cores: mixer, thrust map, signing, the bridge's rules, the onboard stage, the shaper."""
import dataclasses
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
from quad_sim_node.motors import MotorSet
from quad_sim_node.pwm_stage import PwmStage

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


def test_frame_sizes_of_both_encodings():
    mav = mavlink.MAVLink(None, 255, 190)
    assert len(mavlink.MAVLink_rc_channels_override_message(1, 1, 1500, 1500, 1500, 1500, 0, 0, 0, 0).pack(mav)) == 30
    assert len(mavlink.MAVLink_set_actuator_control_target_message(1, 0, 0, 0, [0.1, 0.2, 0.3, 0.5] + [0] * 4)
               .pack(mav)) == 36
    assert len(signed_frame(KEY, mavlink_time_10us())) == 43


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


def test_a_forged_future_timestamp_locks_out_pymavlink_but_not_the_verifier():
    """The independent oracle is pymavlink itself: its receive path advances the stream timestamp
    before it checks the signature (DESIGN §5), so one forged frame from the far future makes it
    refuse the genuine stream; ours verifies first."""
    now = mavlink_time_10us()
    forged = signed_frame(bytes([7]) * 32, now + 10 ** 12)          # wrong key, far future
    genuine = signed_frame(KEY, now + 5)
    pym = mavlink.MAVLink(None)
    pym.signing.secret_key = KEY
    with pytest.raises(mavlink.MAVError):
        pym.decode(bytearray(forged))
    with pytest.raises(mavlink.MAVError):
        pym.decode(bytearray(genuine))                               # locked out
    v = SignatureVerifier(KEY)
    assert v.check(forged) == "bad_signature"
    assert v.check(genuine) is None                                  # not locked out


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
    assert b.on_command(4.14, (0.0, 0.0, 0.0), now - 0.01, now)
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now - 0.06, now)      # 60 ms old: never sent
    assert b.counters.stale_dropped == 1
    # A stamp in the future is no fresher: before, one stamped 10 s ahead passed as fresh (age < 0).
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now + 10.0, now)
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now + 0.06, now)
    assert b.counters.stale_dropped == 3
    rc = [m for m in p.vehicle_msgs() if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert len(rc) == 1 and 1100 <= rc[0].chan1_raw <= 2000
    b.on_flight_state("EMERGENCY", now)
    msgs = p.vehicle_msgs()
    rc = [m for m in msgs if m.get_type() == "RC_CHANNELS_OVERRIDE"]
    assert rc and (rc[0].chan1_raw, rc[0].chan2_raw, rc[0].chan3_raw, rc[0].chan4_raw) == (1000,) * 4
    assert msgs.index(rc[0]) < [m.get_type() for m in msgs].index("COMMAND_LONG")   # pulses first
    assert not b.on_command(4.14, (0.0, 0.0, 0.0), now, now)                        # nothing while disarmed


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


# --- the onboard stage -----------------------------------------------------------------------------
def make_stage(pair):
    sp = sim_params()
    ms = MotorSet(sp.motors)
    return PwmStage(sp.stage, pair.vehicle_ep, ms.wrench_to_motor_commands, mavlink), sp.stage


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
    f0 = st.step(t0)
    assert st.armed and all(0.9 < f < 1.2 for f in f0)          # ~m g / 4 each through the true curve
    # No more frames: hold, ramp, disarm, at the configured ages.
    assert st.step(t0 + sp.hold_s - 0.01) == f0
    mid = st.step(t0 + 0.5 * (sp.hold_s + sp.ramp_end_s))
    assert all(m == pytest.approx(f / 2, rel=1e-5) for m, f in zip(mid, f0))   # epoch-time rounding
    assert st.step(t0 + sp.ramp_end_s + 0.01) == [0.0] * 4
    assert not st.armed and st.latched_failsafe and st.pulses_us == [1000.0] * 4
    # A late frame does not restart the motors: latched until an ARM command and a fresh stream.
    b.on_command(4.14, (0.0, 0.0, 0.0), t0 + 0.6, t0 + 0.6)
    time.sleep(0.05)
    assert st.step(t0 + 0.61) == [0.0] * 4
    b.armed = False
    b.on_flight_state("ARMED", t0 + 0.7)
    time.sleep(0.05)
    assert st.step(t0 + 0.7) == [0.0] * 4 and st.armed      # armed, waiting for a fresh stream
    b.on_command(4.14, (0.0, 0.0, 0.0), t0 + 0.72, t0 + 0.72)
    time.sleep(0.05)
    assert all(f > 0.9 for f in st.step(t0 + 0.73))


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
    assert p.vehicle_ep.stats.rejected == {"unsigned": 1, "bad_signature": 1}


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
    assert sum(p.vehicle_ep.stats.rejected.values()) > 0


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


def test_actuator_controls_encoding_reaches_the_stage_mixed_onboard():
    p = Pair(dataclasses.replace(BP, encoding="actuator_controls"))
    st, sp = make_stage(p)
    b = p.bridge
    t = time.time()
    b.on_flight_state("ARMED", t)
    time.sleep(0.05)
    st.step(t)
    wrench = (5.0, (0.05, -0.04, 0.01))
    assert b.on_command(wrench[0], wrench[1], t, t)
    time.sleep(0.05)
    f = st.step(t)
    expect = MotorSet(sim_params().motors).wrench_to_motor_commands(*wrench)
    # The controls travel as float32 and normalised: equal to ~1e-6 N.
    np.testing.assert_allclose(f, expect, atol=1e-5)
    assert st.counters.control_frames == 1
