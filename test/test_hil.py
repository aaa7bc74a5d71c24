"""Hardware in the loop with real processes, real sockets and ptys: controller -> bridge -> signed
MAVLink -> [shaper] -> emulated onboard stage -> sim -> motion capture -> controller, in real time.

The controller is what `quadfly fly --hil` flies: tracking mode compensating the radio
(config/controller_tracking_75hz_radio.yaml, docs/flight-gains.md: 32 ms of delay margin at 10 + 25 ms).

Tolerances, stated: the bridge's thrust calibration differs from the vehicle's true ESC curves by
~1 % per motor (as on a real vehicle). The front/back imbalance is a constant pitch torque
d ≈ 2 mN·m; the paper's position torque (eq. 38, no integral) would balance it with an offset
d/k̄2 ≈ 0.1 m (measured 0.11 m in paper mode); 5 % loss and 10 ms latency add little.
So: hover RMS and each waypoint's settled error ≤ 0.2 m, the vehicle never lost, the mission completed.
The link is a realistic radio unless a test says otherwise (fly.HilSpec's defaults: 20 + [0, 10] ms
one way, 1 % loss).
"""
import json
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from helpers import CONFIG, ROOT, check_time_base
from quad_bridge.mavlink_link import mavlink, mavlink_time_10us, read_key_file
from quad_bringup import fly
from ros_helpers import new_domain_id, ros_env

pytestmark = pytest.mark.timeout(300)
MISSION = ROOT / "test" / "missions" / "hil_short.yaml"
SIM = [CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml"]
# what `quadfly fly --hil` flies (tracking mode, compensating the radio): off the ground within ~0.2 s of
# the take-off; paper mode's ~0.7 s (eq. 44's lag) is where a 0.1 s mocap stall of a loaded machine is
# motors off (test_safety_ros)
CTRL = [CONFIG / "controller_tracking_75hz_radio.yaml"]
HOVER_PER_MOTOR_N = 0.422 * 9.81 / 4


def fly_hil(tmp_path, monkeypatch, hil, on_flying=None, timeout=120.0, record=False):
    """``record``: only where the bag is used; the recorder is the busiest process of a flight, and a
    real-time flight needs the CPU on time (two suites share 2 cores)."""
    out = tmp_path / "hil"
    s = fly.fly(out, SIM, CTRL, MISSION, domain_id=new_domain_id(), wall_timeout_s=timeout, progress=False, hil=hil,
                on_flying=on_flying, record=record)
    return out, s, json.loads((out / "recording.json").read_text())


def check_tracking(s):
    assert s["result"] == "success", s["reason"]
    ph = {p["name"]: p for p in s["phases"]}
    assert ph["hover"]["rms_m"] < 0.2
    for name in ("waypoint_1", "waypoint_2", "to_circle"):
        assert ph[name]["final_m"] < 0.2, (name, ph[name])
    return ph


def test_hil_mission_over_udp_with_5pct_loss_and_10ms_latency(tmp_path, monkeypatch):
    out, s, rec = fly_hil(tmp_path, monkeypatch, fly.HilSpec(link="udp", loss=0.05, latency_s=0.01, jitter_s=0.0), record=True)
    ph = check_tracking(s)
    check_time_base(out)            # in real time too (its figures once had epoch seconds on the axis)
    d = s["diagnostics"]
    link, sim = d["quad_bridge: link"], d["quad_sim: simulator"]
    assert not any(k.startswith("rejected_") for k in link), link          # nothing forged here
    frames, lost = int(sim["stage_frames_received"]), int(sim["stage_lost"])
    assert lost / (frames + lost) == pytest.approx(0.05, abs=0.03)           # the shaper's 5 %
    # Hover: the true thrust of each motor is m g / 4 whatever the calibration (4 motors, 4
    # equilibrium conditions); within 3 % (residual torques of the noisy loop).
    h = ph["hover"]
    t0 = s["t0_s"] + h["start_s"]                 # recording.json keeps the stamps as received
    m = np.array([r for r in rec["motors"] if t0 + 1.0 <= r[0] <= t0 + h["duration_s"]])
    assert len(m) > 100
    np.testing.assert_allclose(m[:, 1:].mean(axis=0), HOVER_PER_MOTOR_N, rtol=0.03)
    assert all(c is not None for c in s["exit_codes"].values())


def test_hil_mission_over_a_pty_serial_link_at_57600_baud(tmp_path):
    """Through the CLI, as a user runs it: the shaper makes the pty pair and imposes 57 600 baud."""
    out = tmp_path / "hil_serial"
    r = subprocess.run([sys.executable, "-m", "quad_bringup.cli", "fly", "--hil", "--link", "serial", "--baud", "57600",
                        "--mission", str(MISSION), "--out", str(out), "--quiet", "--timeout", "120", "--no-record"],
                       env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=250)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    check_tracking(s)
    link = s["diagnostics"]["quad_bridge: link"]
    # 75 signed 43-byte frames a second (+ heartbeats) on 5760 B/s: ~56 % of the link, from the frames'
    # size as sent over the whole flight (42.9 B a frame). The diagnostics' own figure is the last second
    # of wall time (0.573 idle): a loaded host moves it, so it is only checked against its definition
    frame_b = int(link["bytes_sent"]) / int(link["frames_sent"])
    cap = float(link["capacity_bytes_per_s"])
    assert 0.45 < 75 * frame_b / cap < 0.70, link
    assert float(link["utilisation"]) == pytest.approx(float(link["bytes_per_s"]) / cap, abs=1e-3)
    # a command the pty has not taken one frame period later is dropped, not queued: rare even loaded
    assert int(link["busy_dropped"]) <= 0.02 * int(link["commands"]), link


def test_hil_mission_with_the_mocap_pc_clock_3_s_ahead(tmp_path):
    """vrpn_mocap use_vrpn_timestamps with a mocap PC 3 s ahead: the poses, and so the commands, are
    stamped on its clock. The controller and the bridge estimate the offset (both
    estimate_stamp_offset: true) and fly; before, the bridge's |now - stamp| rule dropped every command.
    Tolerances: as the other HIL flights."""
    sim = tmp_path / "sim_clock.yaml"
    sim.write_text("quad_sim:\n  ros__parameters:\n    mocap:\n      stamps: server\n      server_clock_offset_s: 3.0\n")
    ctrl = tmp_path / "ctrl_clock.yaml"
    ctrl.write_text("sosm_controller:\n  ros__parameters:\n    input:\n      estimate_stamp_offset: true\n")
    bridge = tmp_path / "bridge_clock.yaml"
    bridge.write_text("quad_bridge:\n  ros__parameters:\n    estimate_stamp_offset: true\n")
    out = tmp_path / "hil"
    s = fly.fly(out, SIM + [sim], CTRL + [ctrl], MISSION, domain_id=new_domain_id(), wall_timeout_s=120.0,
                progress=False, hil=fly.HilSpec(link="udp", shaper=False, bridge_files=(CONFIG / "bridge.yaml", bridge)))
    check_tracking(s)
    d = s["diagnostics"]
    link, ctl = d["quad_bridge: link"], d["sosm_controller: flight"]
    # stamp - clock = 3 s less the latency (mocap 10 ms, delivery, and for the bridge the controller): 3 s
    # less a positive latency under 0.1 s, on both
    assert 2.9 < float(ctl["stamp_offset_s"]) < 3.0 and 2.9 < float(link["stamp_offset_s"]) < 3.0, (ctl, link)
    assert int(link["stamp_offset_dropped"]) == 0 and int(ctl["rejected_stamp_offset"]) == 0
    assert int(link["commands_sent"]) > 500, link             # it flew through the bridge


def test_injected_unsigned_replayed_and_forged_frames_are_rejected(tmp_path, monkeypatch):
    sent = {"unsigned": 0, "replayed": 0, "forged": 0}

    def attack(group, node):
        ep = json.loads((tmp_path / "hil" / "hil_endpoints.json").read_text())
        host, port = ep["stage"]["stage_link.udp_local"].rsplit(":", 1)
        key = read_key_file(ep["bridge"]["link.key_file"])

        def run():
            import socket
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            for k in range(60):
                kind = list(sent)[k % 3]
                mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)      # the bridge's own ids
                if kind != "unsigned":
                    mav.signing.secret_key = key if kind == "replayed" else bytes([3]) * 32
                    mav.signing.link_id, mav.signing.sign_outgoing = 1, True
                    mav.signing.timestamp = (mavlink_time_10us() - 10 ** 7 if kind == "replayed"
                                             else mavlink_time_10us() + 10 ** 12)   # forged: far future
                msg = mavlink.MAVLink_rc_channels_override_message(1, 1, 2000, 2000, 2000, 2000, 0, 0, 0, 0)
                sock.sendto(bytes(msg.pack(mav)), (host, int(port)))
                if k % 3 == 0:
                    arm = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)  # disarm!
                    sock.sendto(bytes(arm.pack(mav)), (host, int(port)))
                sent[kind] += 1
                time.sleep(0.05)
        threading.Thread(target=run, daemon=True).start()

    out, s, rec = fly_hil(tmp_path, monkeypatch, fly.HilSpec(link="udp", shaper=False), on_flying=attack)
    check_tracking(s)          # undisturbed: full-throttle and disarm frames never acted on
    sim = s["diagnostics"]["quad_sim: simulator"]
    assert all(n > 0 for n in sent.values())
    assert int(sim["stage_rejected_unsigned"]) >= sent["unsigned"]
    assert int(sim["stage_rejected_replayed"]) >= 1
    assert int(sim["stage_rejected_bad_signature"]) >= 1
    z = np.array(rec["odom"])[:, 3]
    assert z.max() < 1.3                           # 2000 µs on all motors never reached the vehicle


def test_controller_killed_mid_flight_the_stage_stops_the_motors(tmp_path, monkeypatch):
    """kill -9 of the controller in hover: the bridge gets no more commands and sends nothing (a
    command is never resent); the stage holds 0.1 s, ramps to zero by 0.5 s, then minimum pulses
    and a latched disarm. Timed from the stage's last pulse frame (its own record, in simulated time:
    the test's kill and the processes' stalls do not move it); tolerance + 0.15 s: the rotor thrust
    follows the ramp with a 30 ms lag (7.5 % of hover at the ramp's end, < 1 % some 60 ms later) and
    the stage's loop period. "Stopped" is < 1 % of the hover thrust. The vehicle must not climb or fly
    away."""
    killed = {}

    def kill(group, node):
        def run():
            time.sleep(4.0)                       # in hover at 1 m
            killed["t"] = node.now_s()
            killed["z"] = node.truth[2]
            group.kill("sosm_controller")
            # and the simulator stalls for 1 s (SIGSTOP: a loaded host's worst, made certain): the stage it
            # emulates must still fail safe on the vehicle's time, not hold the hover pulses through the
            # catch-up (it was stepped once per late tick: motors at hover until 1 s after the kill)
            time.sleep(0.05)
            group.kill("quad_sim", signal.SIGSTOP)
            time.sleep(1.0)
            group.kill("quad_sim", signal.SIGCONT)
            time.sleep(4.0)
            node.mission.failed = "test: controller killed"
        threading.Thread(target=run, daemon=True).start()

    out, s, rec = fly_hil(tmp_path, monkeypatch, fly.HilSpec(link="udp"), on_flying=kill)
    assert "t" in killed, s["reason"]
    t_kill = killed["t"]
    m = np.array(rec["motors"])
    sim = s["diagnostics"]["quad_sim: simulator"]
    t_last_frame = float(sim["stage_last_frame_s"])
    # At least 0.1 s of them: the flight can end at its crash detection soon after (the vehicle falls), and
    # the stall's catch-up reaches the mission client as a burst its telemetry queue (50) does not all keep
    after = m[m[:, 0] > t_last_frame + 0.5 + 0.15]
    assert len(after) >= 10 and np.all(after[:, 1:] < 0.01 * HOVER_PER_MOTOR_N), len(after)
    before = m[(m[:, 0] > t_kill - 1.0) & (m[:, 0] < t_kill)]
    assert np.all(before[:, 1:] > 0.5)                                  # it was flying
    o = np.array(rec["odom"])
    post = o[o[:, 0] > t_kill]
    assert post[:, 3].max() < killed["z"] + 0.1                         # no climb
    assert post[-1, 3] == pytest.approx(0.0, abs=1e-6)                  # on the ground
    assert math.hypot(post[-1, 1], post[-1, 2]) < 1.0                  # not flown away
    # the motors followed the stage's pulses all along: the plant's own "no command" stop never stood in
    # for the stage's failsafe (it did through the stall while the stage was stepped once per late tick)
    assert int(sim["stale_command_steps"]) == 0
    assert int(sim["stage_failsafe_disarms"]) >= 1 and sim["stage_armed"] == "False"
    assert sim["stage_pulses_us"] == "[1000.0, 1000.0, 1000.0, 1000.0]"        # minimum pulses


def test_garbage_and_corruption_on_the_link_crash_neither_end(tmp_path, monkeypatch):
    out, s, rec = fly_hil(tmp_path, monkeypatch, fly.HilSpec(link="udp", corruption=0.05, garbage_per_s=20.0))
    check_tracking(s)
    sim = s["diagnostics"]["quad_sim: simulator"]
    rejected_at_stage = sum(int(v) for k, v in sim.items() if k.startswith("stage_rejected_"))
    assert rejected_at_stage > 0
    # Every process was alive until the orchestrator stopped it (SIGINT: exit 0, not a crash).
    assert all(code == 0 for name, code in s["exit_codes"].items() if name != "shaper"), s["exit_codes"]
