"""The stage firmware (firmware/pwm_stage): its MAVLink against two other implementations (pymavlink,
node-mavlink), MicroPython compatibility (mpy-cross, imports, the same byte stream under real
MicroPython-wasm and under CPython), and its rules under attack, driven by a scripted clock and byte
stream so that nothing depends on the scheduler."""
import ast
import json
import random
import struct
import subprocess
import sys

import pytest

from helpers import ROOT
from quad_bridge.mavlink_link import mavlink
from quad_sim_node import fake_machine
from quad_sim_node.pwm_stage import FIRMWARE_DIR
from stage_helpers import (BAD_HEADERS, HOVER, KEY, OTHER_KEY, TS0, Gcs, ScriptedStage, armed_stage, bad_header_loss,
                           flood_frames, flood_motors_off, stage_cfg)

sys.path.append(str(FIRMWARE_DIR))
import stage_config  # noqa: E402
import stage_mavlink as fw  # noqa: E402

JS = ROOT / "test" / "js"
FAKE_MACHINE = ROOT / "src" / "quad_sim_node" / "quad_sim_node" / "fake_machine.py"


def node(script, *args, stdin=None):
    r = subprocess.run(["node", str(JS / script), *args], input=stdin, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return r.stdout


def micropython(code, *sources):
    return node("run_micropython.mjs", *map(str, sources), "--", code)


def pymav_class(msgid):
    return mavlink.mavlink_map[msgid]


# --- MAVLink against pymavlink ------------------------------------------------------------------
def test_crc_extra_and_layouts_are_those_of_pymavlink():
    for msgid, (crc_extra, fmt) in fw.MESSAGES.items():
        c = pymav_class(msgid)
        assert crc_extra == c.crc_extra, c.msgname
        # Same wire layout; ours may carry newer extensions at the end (TIMESYNC's targets).
        assert fmt.startswith(c.unpacker.format), (c.msgname, fmt, c.unpacker.format)


def test_crc16_is_pymavlinks_x25():
    from pymavlink.generator.mavcrc import x25crc
    rng = random.Random(1)
    for n in (0, 1, 7, 64, 300):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert fw.crc16(data) == x25crc(data).crc


def random_values(msgid, rng):
    out = []
    for ch in fw.MESSAGES[msgid][1][1:]:
        if ch.isdigit():
            continue
        out.append({"B": lambda: rng.randrange(256), "H": lambda: rng.randrange(65536),
                    "h": lambda: rng.randrange(-32768, 32768), "b": lambda: rng.randrange(-128, 128),
                    "I": lambda: rng.randrange(2 ** 32), "i": lambda: rng.randrange(-2 ** 31, 2 ** 31),
                    "Q": lambda: rng.randrange(2 ** 64), "q": lambda: rng.randrange(-2 ** 63, 2 ** 63),
                    "f": lambda: struct.unpack("<f", struct.pack("<f", rng.uniform(-1e3, 1e3)))[0]}[ch]())
    fmt = fw.MESSAGES[msgid][1]
    if "8f" in fmt:                      # SET_ACTUATOR_CONTROL_TARGET: time, 8 controls, 3 bytes
        head = out[:1]
        return head + [struct.unpack("<f", struct.pack("<f", rng.uniform(-1, 1)))[0] for _ in range(8)] + out[2:]
    return out


def pymav_message(msgid, values):
    """A pymavlink message from our wire-order values (pymavlink's constructor takes XML order)."""
    c = pymav_class(msgid)
    n = len(c.ordered_fieldnames)
    names = c.ordered_fieldnames
    if "8f" in fw.MESSAGES[msgid][1]:
        vals = dict(zip(names, [values[0], list(values[1:9])] + list(values[9:])))
    else:
        vals = dict(zip(names, values[:n]))
    return c(*[vals[f] for f in c.fieldnames]), values[:len(values) if "8f" in fw.MESSAGES[msgid][1] else n]


@pytest.mark.parametrize("signed", [False, True])
def test_our_frames_are_byte_for_byte_pymavlinks_and_each_parses_the_others(signed):
    rng = random.Random(2)
    for msgid in fw.MESSAGES:
        for trial in range(3):
            values = random_values(msgid, rng)
            if trial == 2:                                   # trailing zeros: MAVLink 2 truncation
                values = [v * 0 if k > 0 else v for k, v in enumerate(values)]
            msg, known = pymav_message(msgid, values)
            ours_values = list(known) + [0] * (len(values) - len(known)) if "8f" not in fw.MESSAGES[msgid][1] else values
            mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            mav.seq = 17
            ts = TS0 + trial
            if signed:
                mav.signing.secret_key, mav.signing.link_id, mav.signing.sign_outgoing = KEY, 2, True
                mav.signing.timestamp = ts
            theirs = bytes(msg.pack(mav))
            enc = fw.Encoder(1, 1, KEY if signed else None, 2)
            enc.seq = 17
            ours = enc.frame(msgid, ours_values, ts)
            assert ours == theirs, msg.get_type()
            # ours -> pymavlink (with its own signature check) ...
            rx = mavlink.MAVLink(None)
            if signed:
                rx.signing.secret_key = KEY
            back = rx.decode(bytearray(ours))
            assert back.get_type() == msg.get_type() and back.get_seq() == 17
            # ... and pymavlink -> ours
            p = fw.Parser()
            p.feed(theirs)
            f = p.next_frame()
            assert f is not None and f.msgid == msgid and p.rejected == {}
            assert list(f.fields())[:len(known)] == pytest.approx(list(known)) if "8f" not in fw.MESSAGES[msgid][1] \
                else list(f.fields()) == pytest.approx(values)
            if signed:
                assert fw.Verifier(KEY).check(f) is None


def test_a_forged_future_timestamp_locks_out_pymavlink_but_neither_the_stage_nor_the_bridge():
    """pymavlink advances a stream's timestamp before it checks the signature (docs/design.md, "The real components"): one forged
    frame from the far future makes it refuse the genuine stream. The stage and the bridge's receive
    side (quad_bridge.mavlink_link.SignatureVerifier) verify first."""
    from quad_bridge.mavlink_link import SignatureVerifier, mavlink_time_10us
    now = mavlink_time_10us()
    bridge_side = SignatureVerifier(KEY)
    assert bridge_side.check(Gcs(key=OTHER_KEY, ts=now + 10 ** 12).pulses(HOVER)) == "bad_signature"
    assert bridge_side.check(Gcs(ts=now + 5).pulses(HOVER)) is None
    forged = Gcs(key=OTHER_KEY, ts=TS0 + 10 ** 12).pulses((2000,) * 4)
    genuine = Gcs(ts=TS0 + 5).pulses(HOVER)
    pym = mavlink.MAVLink(None)
    pym.signing.secret_key = KEY
    with pytest.raises(mavlink.MAVError):
        pym.decode(bytearray(forged))
    with pytest.raises(mavlink.MAVError):
        pym.decode(bytearray(genuine))                               # locked out
    v = fw.Verifier(KEY)
    p = fw.Parser()
    p.feed(forged + genuine)
    assert v.check(p.next_frame()) == "bad_signature"
    assert v.check(p.next_frame()) is None                           # not locked out


# --- against node-mavlink (a second implementation, in node) ----------------------------------------
def test_node_mavlink_decodes_and_verifies_every_frame_the_stage_sends():
    s = ScriptedStage()
    g = Gcs()
    s.step(rx=g.heartbeat() + g.arm() + g.timesync(123) + g.ping(99, 7))
    for _ in range(10):
        s.step(13333, g.pulses(HOVER))
    s.step(1_000_000)
    frames = s.tx
    got = json.loads(node("mavlink_second.cjs", stdin=json.dumps({"op": "decode", "key": KEY.hex(),
                                                                  "bytes": b"".join(frames).hex()})))
    names = {m["name"] for m in got}
    assert {"HEARTBEAT", "SYS_STATUS", "SERVO_OUTPUT_RAW", "COMMAND_ACK", "TIMESYNC", "PING"} <= names, names
    assert len(got) == len(frames)
    assert all(m["crc_ok"] and m["signed"] and m["signature_ok"] and m["link_id"] == 2 for m in got)
    assert all((m["sysid"], m["compid"]) == (1, 1) for m in got)
    ack = next(m for m in got if m["name"] == "COMMAND_ACK")["fields"]
    assert (ack["command"], ack["result"], ack["target_system"], ack["target_component"]) == (400, 0, 255, 190)
    ts = next(m for m in got if m["name"] == "TIMESYNC")["fields"]
    assert ts["ts1"] == 123 and ts["tc1"] > 0 and (ts["target_system"], ts["target_component"]) == (255, 190)
    servo = [m["fields"] for m in got if m["name"] == "SERVO_OUTPUT_RAW"]
    assert any([f[f"servo{i}_raw"] for i in range(1, 5)] == list(HOVER) for f in servo)


def test_node_mavlink_frames_drive_the_stage_and_its_forgeries_are_refused():
    def frame(name, seq, fields, key=KEY, ts_ms=1_800_000_000_000):
        return {"name": name, "sysid": 255, "compid": 190, "seq": seq, "link_id": 1, "timestamp_ms": ts_ms,
                "fields": fields}
    msgs = [frame("COMMAND_LONG", 0, {"target_system": 1, "target_component": 1, "command": 400, "param1": 1})]
    msgs += [frame("RC_CHANNELS_OVERRIDE", k + 1, {"target_system": 1, "target_component": 1,
                                                   **{f"chan{i + 1}_raw": HOVER[i] for i in range(4)}}, ts_ms=1_800_000_000_001 + k)
             for k in range(3)]
    genuine = [bytes.fromhex(h) for h in json.loads(node("mavlink_second.cjs", stdin=json.dumps(
        {"op": "encode", "key": KEY.hex(), "messages": msgs})))]
    forged = bytes.fromhex(json.loads(node("mavlink_second.cjs", stdin=json.dumps(
        {"op": "encode", "key": OTHER_KEY.hex(), "messages": [frame("COMMAND_LONG", 9, {
            "target_system": 1, "target_component": 1, "command": 400, "param1": 0}, ts_ms=1_900_000_000_000)]})))[0])
    s = ScriptedStage()
    for f in genuine:
        s.step(13333, f)
    assert s.state == "ACTIVE" and s.pulses() == list(HOVER)
    s.step(1000, forged)                                             # a forged DISARM
    assert s.state == "ACTIVE" and s.fw.rejected_counts() == {"bad_signature": 1}


# --- MicroPython: compile, imports, and the same behaviour under real MicroPython -----------------
MICROPYTHON_MODULES = {"struct", "hashlib", "binascii", "json", "time", "machine", "micropython", "gc", "sys"}
FIRMWARE_FILES = sorted(FIRMWARE_DIR.glob("*.py"))


def test_every_firmware_file_compiles_with_mpy_cross(tmp_path):
    import mpy_cross
    assert FIRMWARE_FILES
    for f in FIRMWARE_FILES + [FAKE_MACHINE, ROOT / "test" / "stage_replay.py"]:
        out = tmp_path / (f.stem + ".mpy")
        r = mpy_cross.run(str(f), "-o", str(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        _, err = r.communicate(timeout=60)
        assert r.returncode == 0 and out.stat().st_size > 0, (f, err)


def test_firmware_imports_only_micropython_modules_and_its_own():
    own = {f.stem for f in FIRMWARE_FILES}
    for f in FIRMWARE_FILES + [FAKE_MACHINE]:
        tree = ast.parse(f.read_text())
        for node_ in ast.walk(tree):
            names = ([a.name for a in node_.names] if isinstance(node_, ast.Import) else
                     [node_.module] if isinstance(node_, ast.ImportFrom) else [])
            for n in names:
                assert n.split(".")[0] in MICROPYTHON_MODULES | own, f"{f.name}: import {n}"
            # Constructs MicroPython does not have.
            assert not isinstance(node_, (ast.AnnAssign, ast.Match, ast.TypeAlias)), f"{f.name}: {ast.dump(node_)[:80]}"
            if isinstance(node_, ast.FormattedValue):
                assert node_.conversion == -1, f"{f.name}: f-string conversion"
            if isinstance(node_, ast.FunctionDef):
                assert node_.returns is None and not any(a.annotation for a in node_.args.args), f"{f.name}: {node_.name}"
            if isinstance(node_, ast.Delete):
                assert not any(isinstance(t, ast.Subscript) for t in node_.targets), f"{f.name}: del x[...]"


def test_ticks_arithmetic_is_micropythons_across_the_wraparound():
    pairs = [(0, 0), (5, 2 ** 30 - 5), (2 ** 30 - 5, 5), (2 ** 29, 0), (2 ** 29 + 1, 0), (123, 2 ** 29 + 124)]
    adds = [(2 ** 30 - 5, 8), (3, -10), (2 ** 30 - 1, 2 ** 29 - 1)]
    code = ("import time\nprint([time.ticks_diff(a, b) for a, b in %r])\nprint([time.ticks_add(a, d) for a, d in %r])"
            % (pairs, adds))
    mp = micropython(code).split("\n")
    assert mp[0] == str([fake_machine.ticks_diff(a, b) for a, b in pairs])
    assert mp[1] == str([fake_machine.ticks_add(a, d) for a, d in adds])


def recorded_stream():
    """One byte stream with everything: genuine, forged, damaged, wrong targets, silent gaps, a re-ARM
    in flight, a kill, TIMESYNC and PING, across a ticks wraparound."""
    rng = random.Random(4)
    g, forger, intruder = Gcs(), Gcs(key=OTHER_KEY, ts=TS0 + 10 ** 9), Gcs(sysid=42)
    steps = [[1000, g.heartbeat().hex(), 1], [1000, g.arm().hex(), 1]]

    def fly(n, ch=HOVER):
        for _ in range(n):
            steps.append([13333, g.pulses(ch).hex(), 1])
    fly(20)
    bad = bytearray(g.pulses((1600,) * 4))
    bad[14] ^= 0x10                                                   # damaged: CRC
    steps.append([13333, bytes(bad).hex(), 1])
    steps.append([13333, forger.pulses((2000,) * 4).hex(), 1])        # forged
    steps.append([13333, g.pulses((2000,) * 4, target=(2, 1)).hex(), 1])   # another vehicle's
    steps.append([13333, g.arm(False, target=(0, 0)).hex(), 1])        # broadcast DISARM
    steps.append([13333, intruder.arm(False).hex(), 1])               # signed, but not the bridge
    steps.append([13333, (g.arm(True, confirmation=1) + g.pulses(HOVER)).hex(), 1])   # re-ARM in flight
    steps.append([13333, (bytes([0xFD, 0xFF, 0, 0, 0, 255, 190, 70, 0, 0]) + g.pulses((1500,) * 4)).hex(), 1])
    steps.append([13333, (g.timesync(777) + g.ping(5555, 3) + g.pulses(HOVER)).hex(), 1])
    fly(10, (999, 1500, 1500, 1500))                                  # out of range: refused, so a gap
    steps += [[20000, "", 1] for _ in range(30)]                      # silence: hold, ramp, failsafe
    steps.append([1000, g.arm().hex(), 1])
    fly(10, (1000, 1200, 1400, 2000))
    steps.append([13333, bytes(rng.randrange(256) for _ in range(300)).hex(), 1])   # noise
    steps.append([13333, g.pulses(HOVER).hex(), 0])                    # kill asserted
    steps += [[13333, g.pulses(HOVER).hex(), 0] for _ in range(3)]
    steps.append([13333, g.arm().hex(), 1])                            # released, re-armed
    fly(5)
    steps += [[250000, "", 1] for _ in range(6)]                       # heartbeats and SYS_STATUS
    return {"cfg": stage_cfg(kill_input=True), "key": KEY.hex(), "ticks0": 2 ** 30 - 400_000,
            "battery_u16": 55000, "steps": steps}


def test_one_byte_stream_gives_identical_outputs_under_micropython_and_cpython(tmp_path):
    script = tmp_path / "stream.json"
    script.write_text(json.dumps(recorded_stream()))
    sources = [FIRMWARE_DIR, FAKE_MACHINE, ROOT / "test" / "stage_replay.py"]
    mp = micropython("import stage_replay\nstage_replay.main('/stream.json')", *sources, script)
    cp = subprocess.run([sys.executable, str(ROOT / "test" / "stage_replay.py"), str(script)], capture_output=True,
                        text=True, timeout=120, env={"PYTHONPATH": f"{FIRMWARE_DIR}:{FAKE_MACHINE.parent}"})
    assert cp.returncode == 0, cp.stderr
    a, b = mp.strip().split("\n"), cp.stdout.strip().split("\n")
    assert len(a) == len(b) == len(recorded_stream()["steps"]) + 2
    for k, (x, y) in enumerate(zip(a, b)):
        assert x == y, f"step {k}:\n micropython {x}\n cpython     {y}"
    states = [line.split()[1] for line in b[:-2]]
    for s in ("ACTIVE", "RAMP", "FAILSAFE", "KILLED", "ARMED"):
        assert s in states
    assert "rearm_acknowledged=1" in b[-2] and "wrong_target=2" in b[-1] and "bad_signature=1" in b[-1]


# --- the stage's rules under attack (scripted clock and byte stream) ---------------------------------
def test_frames_for_another_vehicle_or_from_another_sender_are_not_obeyed_and_are_reported():
    s = ScriptedStage()
    g = Gcs()
    s.step(rx=g.arm(target=(2, 1)))                       # ARM for vehicle 2
    s.step(rx=g.arm(target=(0, 0)))                       # broadcast ARM: not for a vehicle's motors
    assert s.state == "DISARMED" and not s.received("COMMAND_ACK")
    s.step(rx=g.arm(target=(1, 0)))                       # component 0 = every component of vehicle 1
    assert s.state == "ARMED"
    s.step(13333, g.pulses(HOVER))
    s.step(13333, g.arm(False, target=(2, 1)) + g.pulses((2000,) * 4, target=(2, 1)))   # DISARM, pulses for 2
    s.step(13333, Gcs(sysid=42).arm(False))                # signed with the key, but not the bridge
    assert s.state == "ACTIVE" and s.pulses() == list(HOVER)
    assert s.fw.rejected_counts() == {"wrong_target": 4, "wrong_source": 1}
    s.step(1_000_000, g.pulses(HOVER))
    sys_status = s.received("SYS_STATUS")[-1]
    assert sys_status.errors_count1 == 5 and sys_status.errors_comm == 5     # reported to the bridge


def test_pulses_outside_1000_2000_are_refused_whole_and_the_limits_accepted():
    s, g = armed_stage()
    for ch in ((999, 1500, 1500, 1500), (1500, 1500, 1500, 2001), (0, 1500, 1500, 1500), (65535,) * 4):
        s.step(13333, g.pulses(ch))
        assert s.pulses() == list(HOVER)
    s.step(13333, g.pulses((1000, 2000, 1000, 2000)))
    assert s.pulses() == [1000.0, 2000.0, 1000.0, 2000.0]
    assert s.fw.rejected_counts() == {"bad_pulses": 4}


def test_an_arm_resent_in_flight_is_only_acknowledged():
    """The bridge resends ARM when an ACK is lost: the flight must go on, thrust untouched."""
    s, g = armed_stage()
    s.received()
    s.step(1000, g.arm(confirmation=1))
    assert s.state == "ACTIVE" and s.pulses() == list(HOVER)
    ack = s.received("COMMAND_ACK")
    assert len(ack) == 1 and ack[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert s.fw.counters["rearm_acknowledged"] == 1
    for _ in range(5):                                   # still flying on the stream, no re-arm wait
        assert s.step(13333, g.pulses(HOVER)) == list(HOVER)


def test_kill_input_forces_minimum_pulses_and_a_latched_disarm():
    s, g = armed_stage(cfg=stage_cfg(kill_input=True, kill_active_low=True))
    s.board.pins[15] = 0                                 # switch closed to ground
    assert s.step(13333, g.pulses(HOVER)) == [1000.0] * 4 and s.state == "KILLED"
    s.step(1_000_000)
    assert s.received("HEARTBEAT")[-1].system_status == mavlink.MAV_STATE_EMERGENCY
    s.step(13333, g.arm())
    assert s.state == "KILLED" and s.received("COMMAND_ACK")[-1].result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    s.board.pins[15] = 1                                 # released: still disarmed ...
    assert s.step(13333, g.pulses(HOVER)) == [1000.0] * 4 and s.state == "KILLED"
    s.step(13333, g.arm())                               # ... until an ARM and a fresh stream
    assert s.step(13333, g.pulses(HOVER)) == list(HOVER)


def test_failsafe_timing_holds_across_the_ticks_wraparound():
    """The board's ticks_us wraps every 2**30 µs (17.9 min): the stage's ages come from tick
    differences, so hold, ramp and disarm happen at their ages when the wrap falls in between."""
    s, g = armed_stage(ticks0=2 ** 30 - 150_000)         # the wrap comes 0.15 s after boot
    t_frame = s.fw.t_us
    cfg = s.fw.cfg
    s.step(cfg["hold_s"] * 1e6 - 1000 - (s.fw.t_us - t_frame))
    assert s.state == "ACTIVE"
    s.step(0.5 * (cfg["ramp_end_s"] - cfg["hold_s"]) * 1e6 + 1000)
    age = s.fw.t_us - t_frame
    assert s.clock.now < 2 ** 29                        # the clock has wrapped
    frac = (cfg["ramp_end_s"] * 1e6 - age) / ((cfg["ramp_end_s"] - cfg["hold_s"]) * 1e6)
    assert s.pulses() == pytest.approx([1000 + (u - 1000) * frac for u in HOVER], abs=0.002)
    s.step(cfg["ramp_end_s"] * 1e6 - age + 1)
    assert s.state == "FAILSAFE" and s.pulses() == [1000.0] * 4


@pytest.mark.parametrize("rx_bytes_per_step", [256, 4096])
def test_a_flood_cannot_hold_off_the_motors_off_deadline(rx_bytes_per_step):
    """1.5 s of flood (~30 kB per ms offered: forged signed frames and garbage) right after the last
    genuine frame. Parsing costs the stage 10 µs a byte on its own clock (a pessimistic MicroPython
    figure), so the flood really eats its time. Motors off must come at ramp_end_s after the last
    genuine frame plus at most one loop step: the pause plus the cost of the bytes one step reads."""
    cost = 10
    cfg = stage_cfg(rx_bytes_per_step=rx_bytes_per_step, uart_rxbuf_bytes=8192)
    r = flood_motors_off(cfg, cost)
    step_bound_s = (1000 + rx_bytes_per_step * cost) / 1e6
    assert r["state"] == "FAILSAFE" and r["longest_step_s"] <= step_bound_s + 1e-6
    assert cfg["ramp_end_s"] <= r["motors_off_after_s"] <= cfg["ramp_end_s"] + step_bound_s, r
    assert r["rejected"]["bad_signature"] > 100 and r["uart_overrun_bytes"] > 0
    print(f"\nflood, {rx_bytes_per_step} B/step: motors off {r['motors_off_after_s']:.4f} s after the last genuine frame")


def test_a_flood_over_a_real_udp_socket_cannot_hold_off_the_deadline():
    """The same through the simulator's hardware layer and a real socket, the flood queued in the
    socket before the stage steps (so its size does not depend on the scheduler); the stage's clock
    is the test's: 2 ms a step, as in the simulator."""
    from quad_bridge.mavlink_link import UdpTransport
    from quad_sim_node.pwm_stage import EmulatedStage
    from helpers import sim_params
    sp = sim_params()
    rx = UdpTransport(("127.0.0.1", 0), None)
    tx = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", rx.local_port))
    st = EmulatedStage(stage_cfg(), sp.stage_board, rx, KEY)
    g = Gcs()
    t = 0.0
    tx.write(g.arm())
    tx.write(g.pulses(HOVER))
    import time
    time.sleep(0.05)
    st.step(t)
    assert st.state == "ACTIVE"
    t_last = st.fw.last_rx_us
    for f in flood_frames(1500, random.Random(7)):
        tx.write(f)
    time.sleep(0.05)
    off = None
    while t < 1.0:
        t += 0.002
        if st.step(t) == [1000.0] * 4 and off is None:
            off = (st.fw.t_us - t_last) / 1e6
    assert off is not None and 0.5 <= off <= 0.5 + 0.002 + 1e-6, off
    assert st.rejected["bad_signature"] > 100
    rx.close()
    tx.close()


@pytest.mark.parametrize("name", list(BAD_HEADERS))
def test_one_bad_header_loses_no_genuine_frame(name):
    """One injected 10-byte header before a genuine frame, in a 75 Hz stream of one frame per chunk.
    Before (pymavlink's robust parser, the stage's old link layer): frames lost (6 and 2 of 40 here).
    Now: none lost, and none later than the next chunk."""
    r = bad_header_loss(BAD_HEADERS[name])
    print(f"\nheader {name}: genuine frames lost, pymavlink {r['lost_pymavlink']}, stage {r['lost_stage']}; "
          f"a chunk late: {r['late_stage']}")
    assert r["lost_stage"] == 0 and r["late_stage"] <= 1 and r["last_pulse_us"] == 1100 + r["frames"] - 1
    assert r["lost_pymavlink"] > 0          # the 'before' figure: the defect this fixes was real


def test_timesync_and_ping_are_answered_and_sys_status_carries_the_battery():
    s = ScriptedStage()
    g = Gcs()
    s.board.adc_u16[26] = 55000
    s.step(1000, g.heartbeat())
    s.step(2_000_000, g.timesync(123456) + g.ping(987654, 42))
    m = s.received()
    ts = [x for x in m if x.get_type() == "TIMESYNC"]
    assert len(ts) == 1 and ts[0].ts1 == 123456 and ts[0].tc1 == s.fw.t_us * 1000     # the stage's time [ns]
    s.step(1_000_000)
    m += s.received()
    ping = [x for x in m if x.get_type() == "PING"]
    assert len(ping) == 1 and (ping[0].seq, ping[0].time_usec, ping[0].target_system) == (42, 987654, 255)
    st = [x for x in m if x.get_type() == "SYS_STATUS"][-1]
    cfg = s.fw.cfg
    assert st.voltage_battery == round(55000 / 65535 * cfg["adc_ref_v"] * cfg["battery_divider"] * 1000)


def test_nothing_is_sent_before_the_stage_has_a_signing_time():
    """Without a clock, the stage signs with the bridge's newest timestamp plus its own time since:
    before the first genuine frame it has none and stays silent (a frame signed with time 0 would be
    refused by the bridge as a stale stream)."""
    s = ScriptedStage()
    for _ in range(5):
        s.step(500_000)
    assert s.tx == [] and s.fw.counters["tx_held_no_time"] > 0
    s.step(1000, Gcs().heartbeat())
    assert [m.get_type() for m in s.received()] == ["HEARTBEAT", "SERVO_OUTPUT_RAW", "SYS_STATUS"]


def test_a_firmware_exception_is_a_board_reset_pins_quiet_then_disarmed():
    from quad_sim_node.pwm_stage import EmulatedStage
    from helpers import sim_params
    from quad_bridge.mavlink_link import UdpTransport
    rx = UdpTransport(("127.0.0.1", 0), None)
    st = EmulatedStage(stage_cfg(), sim_params().stage_board, rx, KEY)
    st.step(0.0)

    def hang():
        raise MemoryError("memory allocation failed")
    st.fw.step = hang
    assert st.step(0.01) == [0.0] * 4 and st.state == "RESET" and st.resets == 1
    assert st.step(0.01 + st.cfg["watchdog_timeout_s"] - 0.001) == [0.0] * 4
    assert st.step(0.02 + st.cfg["watchdog_timeout_s"]) == [1000.0] * 4 and st.state == "DISARMED"
    rx.close()


@pytest.mark.parametrize("key, value, match", [
    ("hold_s", 0.6, "ramp_end_s = 0.5: must be after hold_s"),
    ("pwm_freq_hz", 600.0, "pwm_freq_hz = 600.0: must lie in"),
    ("pwm_max_us", 2100, "pwm_freq_hz = 496.0: its period must be longer than pwm_max_us"),
    ("rx_bytes_per_step", 1.5, "rx_bytes_per_step = 1.5: must be an integer"),
    ("surprise", 1, "surprise = 1: unknown parameter"),
])
def test_a_bad_board_config_stops_the_stage_with_the_field_and_the_value(key, value, match):
    with pytest.raises(ValueError, match=match):
        stage_config.check(stage_cfg(**{key: value}))
    from quad_common.config import ConfigError
    from quad_sim_node.pwm_stage import StageParams
    from helpers import sim_params
    import dataclasses
    if key in {f.name for f in dataclasses.fields(StageParams)}:
        with pytest.raises(ConfigError):
            dataclasses.replace(sim_params().stage, **{key: value})
