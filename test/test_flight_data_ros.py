"""Flight data over real DDS: a lockstep mission recorded by quad_recorder (what ``quadfly fly`` does
by default), read back by an independent reader (mcap + mcap-ros2-support) and compared with what the
mission client received; the bag replayed through the controller core; plots from it; timed replay
with quad_player; kill -9 of the recorder in mid-flight, then salvage."""
from __future__ import annotations

import bisect
import collections
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import yaml
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from helpers import CONFIG, check_time_base
from quad_common.stamps import stamp_to_ns
from quad_flight_data.bag_reader import Bag
from quad_flight_data.bag_format import BagError
from quad_flight_data.salvage import salvage
from ros_helpers import LATCHED, Probe, new_domain_id, ros_env

pytestmark = pytest.mark.timeout(300)
PY = sys.executable


def fly(out: Path, domain: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([PY, "-m", "quad_bringup.cli", "fly", "--out", str(out), "--quiet", "--domain-id", str(domain), *extra],
                            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def independent(bag: Path) -> dict[str, list]:
    """topic -> [(log_time_ns, decoded)] read by mcap-ros2-support alone."""
    out: dict[str, list] = {}
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _, ch, msg, dec in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                out.setdefault(ch.topic, []).append((msg.log_time, dec))
    return out


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("recorded") / "flight"
    p = fly(out, new_domain_id())
    stdout, stderr = p.communicate(timeout=280)
    assert p.returncode == 0, stdout + stderr
    (out.parent / "stdout.txt").write_text(stdout)
    return out


def test_summary_table_and_figures_share_one_time_base(flight):
    """summary.json, the printed table and every figure in seconds after the arm request (they once had
    three: absolute sim time, time since the bag began, time since the arm request)."""
    s = check_time_base(flight)
    assert s["phases"][0]["name"] == "arm" and s["phases"][0]["start_s"] == 0.0
    table = {}
    for line in (flight.parent / "stdout.txt").read_text().splitlines():
        cols = line.split()
        if cols and cols[0] in {p["name"] for p in s["phases"]}:
            table[cols[0]] = float(cols[1])
    assert table == {p["name"]: pytest.approx(p["start_s"], abs=0.006) for p in s["phases"]}     # %.2f


def test_the_recorded_bag_holds_what_was_published(flight):
    bag = flight / "bag"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    msgs = independent(bag)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert {t: len(v) for t, v in msgs.items()} == {t: n for t, n in counts.items() if n}
    for t in ("/vrpn_mocap/quad/pose", "/vrpn_mocap/quad/twist", "/command_wrench", "/quad_sim/odom",
              "/quad_sim/motors", "/sosm_controller/requests", "/sosm_controller/sigma", "/flight_state",
              "/clock", "/diagnostics"):
        assert counts.get(t, 0) > 0, t
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
           for t in meta["topics_with_message_count"]}
    assert qos["/vrpn_mocap/quad/pose"]["reliability"] == "best_effort"      # as the sim (vrpn_mocap) offers
    assert qos["/flight_state"]["durability"] == "transient_local"
    assert qos["/command_wrench"]["reliability"] == "reliable"
    # written as Jazzy's rosbag2 writes what the graph reports (test_flight_data.JAZZY_BEST_EFFORT), in
    # metadata.yaml and in each MCAP channel, read by mcap and by rosbags
    from test_flight_data import JAZZY_BEST_EFFORT
    assert [qos["/vrpn_mocap/quad/pose"]] == yaml.safe_load(JAZZY_BEST_EFFORT)
    with open(sorted(bag.glob("*.mcap"))[0], "rb") as fh:
        channels = {c.topic: c.metadata for c in make_reader(fh).get_summary().channels.values()}
    assert channels["/vrpn_mocap/quad/pose"]["offered_qos_profiles"] == JAZZY_BEST_EFFORT
    assert all(yaml.safe_load(c["offered_qos_profiles"])[0]["history"] == "unknown" for c in channels.values())
    with Bag(bag) as b:
        q = b.topics["/flight_state"].offered_qos[0]
        assert (q.history.name, q.depth, q.durability.name, q.deadline.sec) == ("UNKNOWN", 0, "TRANSIENT_LOCAL",
                                                                                 9223372036)
    # the flight from before arming to after landing, 75 Hz motion capture without a gap
    states = [m.data for _, m in msgs["/flight_state"]]
    assert states[0] == "DISARMED" and "FLYING" in states and states[-1] == "DISARMED"
    stamps = np.array([stamp_to_ns(m.header.stamp) for _, m in msgs["/vrpn_mocap/quad/pose"]])
    # vrpn_mocap's stamps: its 100 Hz poll instants, so at 75 Hz 10 or 20 ms apart, 13.3 ms on average
    d = np.diff(stamps)
    assert np.all(d > 0) and d.max() <= 20_000_000 + 1000 and abs(d.mean() - 13_333_333) < 200_000
    assert np.all(np.diff([t for t, _ in msgs["/clock"]]) >= 0)                          # log time in order
    # Against a second witness: every command the mission client received after the recording started
    # is in the bag, with the same values bit for bit. A stamp may carry two commands: a failsafe's
    # (stamped from the last pose on, flight_core.command_stamp_s) and the next pose's (seen once, in
    # a two-suite run: a LEVEL_HOLD for one 10 ms step), so both sides are counted as multisets.
    rec = json.loads((flight / "recording.json").read_text())
    bag_cmd = collections.Counter((stamp_to_ns(m.header.stamp), (m.wrench.force.z, m.wrench.torque.x,
                                   m.wrench.torque.y, m.wrench.torque.z)) for _, m in msgs["/command_wrench"])
    first = min(ns for ns, _ in bag_cmd)
    seen = collections.Counter((round(c[0] * 1e9), tuple(c[1:])) for c in rec["cmd"] if round(c[0] * 1e9) >= first)
    assert seen.total() > 0.5 * bag_cmd.total() > 1500     # a busy mission client misses some (KEEP_LAST)
    assert not seen - bag_cmd, sorted(seen - bag_cmd)[:5]
    # the flight's own summary came from this bag
    s = json.loads((flight / "summary.json").read_text())
    assert s["bag"] == str(bag) and s["bag_summary"]["commands"]["count"] == bag_cmd.total()


def test_replay_through_the_controller_reproduces_every_command(flight, tmp_path):
    cli = [PY, "-m", "quad_bringup.cli", "bag", "rerun", str(flight / "bag"), "--quiet"]
    r = subprocess.run(cli + ["--params", str(CONFIG / "controller_tracking_75hz.yaml"), str(CONFIG / "controller_sim.yaml"), "--expect-identical",
                              "--out", str(tmp_path / "same")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    same = json.loads((tmp_path / "same" / "rerun.json").read_text())
    assert same["identical"] and same["commands_replayed"] == same["commands_recorded"] > 3000
    assert same["requests"] >= 8 and same["requests_unplaced"] == 0
    assert same["input_log"] and same["inputs_missing"] == 0           # in the controller's order and times
    assert all(f["max_abs"] == 0.0 for f in same["fields"].values())
    # other gains: what would have been commanded differs, from the take-off on (the mission phases
    # are the recorded ones: the replay is open loop)
    gains = tmp_path / "gains.yaml"
    gains.write_text("sosm_controller:\n  ros__parameters:\n    gains:\n      alpha: 16.0\n")     # 12 flown
    r = subprocess.run(cli + ["--params", str(CONFIG / "controller_tracking_75hz.yaml"), str(CONFIG / "controller_sim.yaml"), str(gains),
                              "--out", str(tmp_path / "other")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    other = json.loads((tmp_path / "other" / "rerun.json").read_text())
    assert not other["identical"]
    tx = other["fields"]["command_wrench torque_x_nm"]
    assert 1e-4 < tx["max_abs"] < 0.05 and tx["first_divergence_s"] > 0
    assert other["fields"]["command_wrench thrust_n"]["max_abs"] == 0.0     # α acts on attitude only
    assert "| command_wrench torque_x_nm |" in (tmp_path / "other" / "rerun.md").read_text()


def test_plots_come_from_the_bag(flight, tmp_path):
    out = tmp_path / "plots"
    r = subprocess.run([Path(PY).parent / "quadplot", str(flight / "bag"), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    for f in ("path_3d.png", "position.png", "attitude.png", "commands.png", "sliding.png", "motors.png",
              "mocap.png"):
        assert (out / f).stat().st_size > 10000, f
    m = json.loads((out / "summary.json").read_text())
    msgs = independent(flight / "bag")
    cmd = np.array([m_.wrench.force.z for _, m_ in msgs["/command_wrench"]])
    assert m["commands"]["count"] == len(cmd) and m["commands"]["thrust_max_n"] == cmd.max()
    assert m["mocap"]["samples"] == len(msgs["/vrpn_mocap/quad/pose"]) and m["mocap"]["dropouts"] == 0
    assert m["mocap"]["rate_hz"] == pytest.approx(75.0, abs=0.5)
    assert m["tracking"]["rms_m"] < 0.5 and "FLYING" in m["states"]
    # quadplot alone: t = 0 at the first arm the controller accepted (its request log), where the
    # flight-state line ARMED then sits (same clock; the state line at the recorder's log time, which may
    # trail by the lockstep's allowed recorder lag, 50 ms, plus a delivery on a busy host: 0.25 s, against
    # the 6 s the lines were once off)
    assert m["time_origin"] == "the controller's first accepted arm request"
    assert min(abs(t) for t in m["figures"]["position.png"]["marks_s"]) < 0.25
    assert m["figures"]["position.png"]["t_min_s"] < 0.0          # recorded from before arming
    assert "tracking while FLYING" in (out / "summary.md").read_text()


def test_timed_replay_keeps_order_and_spacing(flight):
    domain = new_domain_id()
    bag = flight / "bag"
    msgs = independent(bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    t_start = meta["starting_time"]["nanoseconds_since_epoch"]        # the offset counts from here
    offset_s, rate = 10.0, 2.0
    want = [(t, stamp_to_ns(m.header.stamp)) for t, m in msgs["/command_wrench"]
            if t >= t_start + offset_s * 1e9][:600]                 # 600 commands: ~8 s of bag, ~4 s played
    probe = Probe(domain)
    got_clock = probe.sub(Clock, "/clock", 1000)
    got_cmd: list = []
    sent_ns: list[int] = []

    def on_cmd(m, info):
        sent_ns.append(info["source_timestamp"])      # the player's DDS write time: this process's stalls do not move it
        got_cmd.append(m)
    probe.node.create_subscription(WrenchStamped, "/replayed/command_wrench", on_cmd, 1000)
    # qos_depth: a reliable KEEP_LAST 10 writer (rosbag2's default) drops what a stalled subscriber has not
    # taken 10 messages (67 ms) later; every message is compared here
    player = subprocess.Popen([Path(PY).parent / "quad_player", "--ros-args", "--params-file",
                               str(CONFIG / "player.yaml"), "-p", f"bag_path:={bag}", "-p", f"rate:={rate}",
                               "-p", f"start_offset_s:={offset_s}", "-p", "topics:=/command_wrench",
                               "-p", "remap:=/command_wrench:=/replayed/command_wrench",
                               "-p", "publish_clock:=true", "-p", "start_delay_s:=5.0", "-p", "qos_depth:=1000"],
                              env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        probe.spin_until(lambda: len(got_cmd) >= len(want), 120, "replayed commands")
    finally:
        player.send_signal(signal.SIGINT)
        log = player.communicate(timeout=20)[0]
        probe.close()
    assert re.search(r" 0 %: [0-9.]+ of [0-9.]+ s of the bag, 1 messages played", log), log   # how far it is
    # every message, in the recorded order, from the first this subscriber got: it matches the player's
    # publisher during start_delay_s (5 s), and on a busy host discovery can take longer than that
    got = [stamp_to_ns(m.header.stamp) for m in got_cmd]
    k0 = [s for _, s in want].index(got[0])
    assert len(want) - k0 >= 300, k0
    want = want[k0:]
    assert got[:len(want)] == [s for _, s in want]
    # spacing: the recorded log-time intervals, halved (rate 2). The player sleeps to each due time and is
    # never early; a stall of the player makes the messages due meanwhile late, and the next on time
    # again. So the slope of its send times against the schedule is 1 wherever it ran (rate 1 would give
    # 2, rate 4 0.5), and the median of pairwise slopes (Theil-Sen) holds it while less than ~29 % of the
    # 4 s (> 1 s of stalls) are late. How closely the sends follow the schedule is a measurement.
    rec_t = np.array([(t - want[0][0]) * 1e-9 / rate for t, _ in want])
    sent = (np.array(sent_ns[:len(want)]) - sent_ns[0]) * 1e-9
    slope = scipy.stats.theilslopes(sent, rec_t).slope
    assert 0.75 < slope < 1.5, slope
    err = sent - rec_t
    err -= np.median(err)
    print(f"replay timing (player's send times): slope {slope:.3f}, |error| max {np.abs(err).max() * 1e3:.1f} "
          f"ms, median {np.median(np.abs(err)) * 1e3:.1f} ms")
    # /clock carries bag time, monotonic, in the played window
    clock = [stamp_to_ns(c.clock) for c in got_clock]
    assert clock and np.all(np.diff(clock) >= 0) and clock[0] >= t_start + offset_s * 1e9 - 1e6


def test_kill_9_of_the_recorder_mid_flight_is_salvaged(tmp_path):
    domain = new_domain_id()
    out = tmp_path / "flight"
    p = fly(out, domain)
    probe = Probe(domain, "kill_witness")
    clock = probe.sub(Clock, "/clock", 10)
    state = probe.sub(String, "/flight_state", LATCHED)
    got_cmd: list = []
    arrival: dict[int, float] = {}

    def on_cmd(m):
        got_cmd.append(m)
        arrival[stamp_to_ns(m.header.stamp)] = time.monotonic()
    probe.node.create_subscription(WrenchStamped, "/command_wrench", on_cmd, 1000)
    try:
        # 5 s of simulated flight after take-off, then kill -9 the recorder. Counted from FLYING, not from the
        # sim's start: the lockstep runs while the mission waits for its nodes, and at 5x a fixed 15 s of
        # simulated time came before the arming (a clean-clone run; the mission then fails, as it should)
        probe.spin_until(lambda: state and state[-1].data == "FLYING", 120, "FLYING")
        t_flying = stamp_to_ns(clock[-1].clock) if clock else 0
        probe.spin_until(lambda: clock and stamp_to_ns(clock[-1].clock) > t_flying + 5e9, 120, "5 s of flight")
        # then the recorder's next flush, seen as its storage file growing while it runs (it is never
        # closed before the kill): a copy of the file as it stands then is what it had put on disk
        mcap = out / "bag" / "bag_0.mcap"
        size0 = mcap.stat().st_size
        probe.spin_until(lambda: mcap.stat().st_size > size0, 120, "a flush of the bag during the flight")
        snapshot = tmp_path / "on_disk_before_kill" / "bag"
        snapshot.mkdir(parents=True)
        shutil.copyfile(mcap, snapshot / "bag_0.mcap")
        pid = next(int(d) for d in os.listdir("/proc") if d.isdigit() and _is_recorder(d, out))
        os.kill(pid, signal.SIGKILL)
        kill_wall = time.monotonic()
        probe.spin(0.5)
    finally:
        probe.close()
    stdout, stderr = p.communicate(timeout=280)
    assert p.returncode == 0, stdout + stderr             # the flight itself goes on
    s = json.loads((out / "summary.json").read_text())
    assert s["recorder_failure"]["exit_code"] == -9 and s["bag"].endswith("bag_salvaged")
    with pytest.raises(BagError, match="salvage"):
        Bag(out / "bag")
    with Bag(out / "bag_salvaged") as b:
        saved = [stamp_to_ns(b.decode(t, raw).header.stamp) for t, _, raw in b.messages(["/command_wrench"])]
    published = [stamp_to_ns(m.header.stamp) for m in got_cmd]
    assert saved == sorted(saved)
    # what survived, against what this witness saw published: exactly the commands up to the last
    # flush before the kill, none missing, none invented. Compared from when both were surely
    # receiving: the recorder subscribes to command_wrench some 0.2 s into the run (discovery; the
    # mission arms only after it has), and the witness can miss a few while it starts up (the
    # controller's publisher keeps one message, reliable KEEP_LAST 1). Both seen in clean-clone runs.
    # The witness can also miss some later when the host is busy (same reason): "invented" is judged
    # only where it saw every command, between two it received one sample period (13.3 ms) apart.
    lo = max(saved[0], sorted(published)[50])
    pub = sorted(set(published))
    seen_all = [(a, b) for a, b in zip(pub, pub[1:]) if b - a < 1.5e9 / 75]

    def witnessed(ns: int) -> bool:
        i = bisect.bisect_right(seen_all, (ns, 2**63)) - 1
        return i >= 0 and seen_all[i][0] <= ns <= seen_all[i][1]
    invented = [ns for ns in saved if ns >= lo and witnessed(ns) and ns not in set(pub)]
    assert not invented, invented
    assert set(ns for ns in published if lo <= ns <= saved[-1]) <= set(saved)
    # what the recorder had flushed before the kill survives it, in order, and the salvaged bag begins
    # with it (the copy may end inside a chunk being written: salvage keeps the complete ones). How much
    # came after the last flush, in time, is the writer's rule: flush_period_s on its own clock
    # (test_flight_data's kill test, exactly), polled every 0.1 s here; a busy host stretches it (0.52 s seen with two suites
    # on 2 cores, 0.3 s idle), so it is a measurement, not a pass criterion
    rep = salvage(snapshot)
    with Bag(rep.output) as b:
        flushed = [stamp_to_ns(b.decode(t, raw).header.stamp) for t, _, raw in b.messages(["/command_wrench"])]
    assert flushed and saved[:len(flushed)] == flushed, (len(flushed), len(saved))
    lost_s = kill_wall - arrival[saved[-1]]
    lost_commands = sum(1 for ns, t in arrival.items() if ns > saved[-1] and t < kill_wall)
    print(f"kill -9: {len(flushed)} commands on disk at the flush before, {len(saved)} salvaged; "
          f"lost the last {lost_s:.3f} s of wall time, {lost_commands} commands")


def _is_recorder(pid: str, out: Path) -> bool:
    try:
        cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()
    except OSError:
        return False
    return "quad_recorder" in cmd and str(out / "bag") in cmd
