"""Flight data cores without ROS: the rosbag2 writer read back by independent readers (the ``mcap``
and ``mcap-ros2-support`` packages, sqlite3 directly), splitting, metadata, the crash-loss window of a
killed writer, salvage, replay schedule, bad input."""
from __future__ import annotations

import hashlib
import os
import signal
import sqlite3
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from quad_flight_data.bag_format import BagError, TypeInfo, qos, type_info, typestore
from quad_flight_data.bag_reader import Bag
from quad_flight_data.bag_writer import BagWriter
from quad_flight_data.player import PlayerParams, Schedule, publisher_qos
from quad_flight_data.salvage import salvage

TS = typestore()
POSE = "geometry_msgs/msg/PoseStamped"
STRING = "std_msgs/msg/String"


# The offered QoS of a best-effort publisher as Jazzy's rosbag2 records it, hand-written from
# rosbag2_storage/src/rosbag2_storage/qos.cpp (encode: history, depth, reliability, durability, deadline,
# lifespan, liveliness, lease, avoid_ros_namespace_conventions; yaml-cpp block style) and from what the
# graph reports for a publisher (rclpy get_publishers_info_by_topic with rmw_fastrtps: history unknown,
# depth 0, infinite durations as rmw_time_t {sec: 9223372036, nsec: 854775807}, liveliness automatic).
INF = "\n    sec: 9223372036\n    nsec: 854775807"
JAZZY_BEST_EFFORT = (f"- history: unknown\n  depth: 0\n  reliability: best_effort\n  durability: volatile\n"
                     f"  deadline:{INF}\n  lifespan:{INF}\n  liveliness: automatic\n"
                     f"  liveliness_lease_duration:{INF}\n  avoid_ros_namespace_conventions: false")


def pose_cdr(i: int, t_ns: int) -> bytes:
    P = TS.types[POSE]
    H, T = TS.types["std_msgs/msg/Header"], TS.types["builtin_interfaces/msg/Time"]
    Pose, Pt, Q = TS.types["geometry_msgs/msg/Pose"], TS.types["geometry_msgs/msg/Point"], TS.types[
        "geometry_msgs/msg/Quaternion"]
    m = P(H(T(*divmod(t_ns, 10**9)), "world"), Pose(Pt(0.001 * i, -0.5 * i, 1.0 + i), Q(0.0, 0.0, 0.0, 1.0)))
    return TS.serialize_cdr(m, POSE)


def string_cdr(text: str) -> bytes:
    return TS.serialize_cdr(TS.types[STRING](data=text), STRING)


def write_bag(path: Path, storage: str, n: int = 200, period_ns: int = 10_000_000, **kw) -> list[int]:
    t0 = 1_700_000_000_000_000_000
    times = []
    with BagWriter(path, storage=storage, **kw) as w:
        w.add_topic("/vrpn_mocap/quad/pose", POSE, [qos(False, False)])
        w.add_topic("/flight_state", STRING, [qos(True, True)])
        for i in range(n):
            t = t0 + i * period_ns
            w.write("/vrpn_mocap/quad/pose", t, pose_cdr(i, t))
            if i % 50 == 0:
                w.write("/flight_state", t, string_cdr(f"S{i}"))
            times.append(t)
    return times


def mcap_messages(path: Path):
    """Every message of every .mcap file of a bag, decoded by mcap-ros2-support (not rosbags)."""
    out = []
    for f in sorted(path.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1])):
        with open(f, "rb") as fh:
            r = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in r.iter_decoded_messages():
                out.append((channel.topic, message.log_time, decoded, schema.name, channel.metadata))
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_round_trip_through_independent_readers(tmp_path, storage):
    bag = tmp_path / "b"
    times = write_bag(bag, storage)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    # rosbag2 Jazzy's metadata (version 9), field by field as ros2 bag info reads it.
    assert meta["version"] == 9 and meta["storage_identifier"] == storage and meta["ros_distro"] == "jazzy"
    assert meta["message_count"] == 204
    assert meta["relative_file_paths"] == [f"b_0.{'mcap' if storage == 'mcap' else 'db3'}"]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == times[0]
    assert meta["duration"]["nanoseconds"] == times[-1] - times[0]
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    pose = topics["/vrpn_mocap/quad/pose"]
    assert pose["message_count"] == 200
    assert pose["topic_metadata"]["type_description_hash"] == TS.hash_rihs01(POSE)
    assert pose["topic_metadata"]["offered_qos_profiles"] == yaml.safe_load(JAZZY_BEST_EFFORT)
    assert topics["/flight_state"]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    if storage == "mcap":
        msgs = mcap_messages(bag)
        poses = [m for m in msgs if m[0] == "/vrpn_mocap/quad/pose"]
        assert [m[1] for m in poses] == times
        assert poses[7][2].pose.position.y == -3.5 and poses[7][2].header.frame_id == "world"
        assert poses[7][3] == POSE and poses[7][4]["offered_qos_profiles"] == JAZZY_BEST_EFFORT
        assert [m[2].data for m in msgs if m[0] == "/flight_state"] == ["S0", "S50", "S100", "S150"]
    else:
        db = sqlite3.connect(bag / "b_0.db3")
        rows = db.execute("SELECT t.name, m.timestamp, m.data FROM messages m JOIN topics t ON t.id = m.topic_id "
                          "ORDER BY m.id").fetchall()
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"    # one file once closed
        assert [r[1] for r in rows if r[0] == "/vrpn_mocap/quad/pose"] == times
        # CDR bytes exactly as serialised: the writer stores what the wire carried
        poses = [r for r in rows if r[0] == "/vrpn_mocap/quad/pose"]
        assert bytes(poses[1][2]) == pose_cdr(1, times[1])
        assert db.execute("SELECT offered_qos_profiles FROM topics WHERE name='/vrpn_mocap/quad/pose'"
                          ).fetchone()[0] == JAZZY_BEST_EFFORT
    with Bag(bag) as b:                                     # and the suite's own reader (rosbags)
        assert b.topics["/vrpn_mocap/quad/pose"].count == 200
        got = [b.decode(t, raw).pose.position.z for t, _, raw in b.messages(["/vrpn_mocap/quad/pose"])]
        assert got == [1.0 + i for i in range(200)]


def test_the_recorder_writes_what_the_graph_reports(tmp_path):
    """Finite durations as rmw_time_t (1.5 s = {sec: 1, nsec: 500000000}); a profile whose history the
    graph does report is written with it; subscription QoS adapted as rosbag2 adapts it."""
    from quad_flight_data.recorder import OfferedQos, Recorder, RecorderParams
    p = RecorderParams(bag_path=str(tmp_path / "r"), storage="mcap", compression="none", topics="all",
                       exclude_regex="", discovery_period_s=0.5, split_max_duration_s=0.0, split_max_bytes=0,
                       flush_period_s=0.2, fsync=False, queue_depth=100, progress_period_s=0.01,
                       take_period_s=0.0)
    rec = Recorder(p)
    assert rec.add_topic("/a", STRING, [OfferedQos(True, True, deadline_ns=1_500_000_000),
                                        OfferedQos(False, True, "keep_last", 7, liveliness="manual_by_topic")]) \
        == (False, True)                       # best effort unless all are reliable; latched if all are
    rec.close()
    meta = yaml.safe_load((tmp_path / "r" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    a, b = meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"]
    assert a["deadline"] == {"sec": 1, "nsec": 500_000_000} and a["history"] == "unknown" and a["depth"] == 0
    assert a["lifespan"] == {"sec": 9223372036, "nsec": 854775807}
    assert (b["history"], b["depth"], b["liveliness"], b["reliability"]) == ("keep_last", 7, "manual_by_topic",
                                                                             "best_effort")
    with Bag(tmp_path / "r") as bag:
        depth = publisher_qos(bag.topics["/a"].offered_qos)[2]
    assert depth == 7                           # replay: a recorded keep_last depth, else rosbag2's 10
    assert publisher_qos([qos(True, False)])[2] == 10


def test_split_by_duration_and_size(tmp_path):
    times = write_bag(tmp_path / "d", "mcap", n=300, split_max_duration_s=1.0)      # 3 s of data
    meta = yaml.safe_load((tmp_path / "d" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == ["d_0.mcap", "d_1.mcap", "d_2.mcap"]
    assert [f["message_count"] for f in meta["files"]] == [102, 102, 102]   # 100 poses + 2 states each
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"]
    assert [m[1] for m in mcap_messages(tmp_path / "d") if m[0] == "/vrpn_mocap/quad/pose"] == times
    for f in meta["files"]:            # each file is complete on its own (summary and footer)
        with open(tmp_path / "d" / f["path"], "rb") as fh:
            assert make_reader(fh).get_summary().statistics.message_count == f["message_count"]
    size = len(pose_cdr(1, 1))
    write_bag(tmp_path / "s", "sqlite3", n=300, split_max_bytes=100 * size)
    meta = yaml.safe_load((tmp_path / "s" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    # a file is closed at the first message once it holds 100 poses' worth of bytes
    assert [f["message_count"] for f in meta["files"]] == [102, 102, 102]
    with Bag(tmp_path / "s") as b:
        assert b.topics["/vrpn_mocap/quad/pose"].count == 300


def test_a_bag_is_never_overwritten_and_bad_settings_fail_at_construction(tmp_path):
    write_bag(tmp_path / "b", "mcap", n=3)
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "b")
    with pytest.raises(BagError, match="storage: 'rosbag1'"):
        BagWriter(tmp_path / "c", storage="rosbag1")
    with pytest.raises(BagError, match="compression: 'zstd' needs storage mcap"):
        BagWriter(tmp_path / "c", storage="sqlite3", compression="zstd")
    with pytest.raises(BagError, match="split_max_duration_s: -1"):
        BagWriter(tmp_path / "c", split_max_duration_s=-1)
    with pytest.raises(BagError, match="my_msgs/msg/Foo"):
        type_info("my_msgs/msg/Foo")


# --- crash safety ------------------------------------------------------------------------------

WRITER = textwrap.dedent("""
    import sys, time
    sys.path[:0] = {path!r}
    from test_flight_data import pose_cdr
    from quad_flight_data.bag_writer import BagWriter
    from quad_flight_data.bag_format import qos
    w = BagWriter(sys.argv[1], storage=sys.argv[2], flush_period_s={flush})
    w.add_topic("/vrpn_mocap/quad/pose", "geometry_msgs/msg/PoseStamped", [qos(False, False)])
    t0 = time.monotonic_ns()              # the writer's own clock starts here: its first period ends 0.2 s on
    i = 0
    while True:
        t = t0 + i * {step_ns}  # a message every step, on a clock a stalled process cannot stretch
        print("w", i, t, flush=True)      # before write: the parent knows what may be in the bag
        w.write("/vrpn_mocap/quad/pose", t, pose_cdr(i, t))
        print("ok", i, flush=True)        # after write returned: what must be in it (sqlite3)
        w.poll(now_monotonic_s=t * 1e-9)
        i += 1
        time.sleep(0.001)
""")
STEP_NS = 5_000_000


def _killed_writer(tmp_path: Path, storage: str, flush_s: float, messages: int):
    """(bag, announced, returned): the stamps of the messages handed to write(), in order, and how many
    of those write() had returned from when the kill landed (the one in between is in flight: on disk
    or not, the child cannot have said). Killed once ``messages`` writes have returned, however long
    that takes on a loaded machine."""
    bag = tmp_path / f"killed_{storage}"
    src = WRITER.format(path=[str(Path(__file__).parent)] + sys.path, flush=flush_s, step_ns=STEP_NS)
    p = subprocess.Popen([sys.executable, "-c", src, str(bag), storage], stdout=subprocess.PIPE, text=True)
    seen = []
    while sum(1 for ln in seen if ln.startswith("ok ")) < messages:
        line = p.stdout.readline()
        assert line, "the writer died on its own"
        seen.append(line)
    os.kill(p.pid, signal.SIGKILL)
    out, _ = p.communicate()
    lines = [ln.split() for ln in "".join(seen).splitlines() + out.splitlines()]
    announced = [int(f[2]) for f in lines if len(f) == 3 and f[0] == "w"]
    returned = sum(1 for f in lines if len(f) == 2 and f[0] == "ok")
    return bag, announced, returned


@pytest.mark.parametrize("storage,flush_s", [("mcap", 0.2), ("sqlite3", 0.2)])
def test_kill_9_loses_at_most_the_flush_window_and_salvage_recovers_the_rest(tmp_path, storage, flush_s):
    bag, announced, returned = _killed_writer(tmp_path, storage, flush_s, 300)       # ~2 s of writing
    assert returned >= 300 and returned <= len(announced) <= returned + 1
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError, match="salvage"):          # the reader says what to do, naming the bag
        Bag(bag)
    before = {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in bag.iterdir()}
    rep = salvage(bag)
    assert {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in bag.iterdir()} == before   # untouched
    with Bag(rep.output) as b:
        got = [b.decode(t, raw).header.stamp for t, _, raw in b.messages()]
    got_ns = [s.sec * 10**9 + s.nanosec for s in got]
    assert got_ns == announced[:len(got_ns)]                # a prefix of what was handed over, in order
    if storage == "sqlite3":
        # autocommit in WAL: everything write() returned from is on disk; the one in flight may be
        assert len(got_ns) >= returned
    else:
        # MCAP: what was flushed survives; the open chunk is lost. poll() flushes at the first message
        # at least flush_s after the last flush, in the writer's clock (the stamps; in float seconds, so
        # an exact 0.2 s can round to one step later): the last surviving message is the last flush's,
        # and whatever came after it spans at most flush_s plus one step (a kill inside a flush tears
        # that chunk: the previous flush's message is then the last one)
        lost_s = (announced[returned - 1] - got_ns[-1]) * 1e-9
        assert 0 <= lost_s <= flush_s + STEP_NS * 1e-9 + 1e-6, lost_s
        assert not rep.files[0].complete


def test_salvage_of_a_truncated_mcap_gives_the_complete_chunks_and_never_a_traceback(tmp_path):
    bag = tmp_path / "t"
    times = write_bag(bag, "mcap", n=400, mcap_chunk_bytes=2000)
    data = (bag / "t_0.mcap").read_bytes()
    for cut in (len(data) // 3, len(data) // 2, len(data) - 100):
        d = tmp_path / f"cut{cut}"
        d.mkdir()
        (d / "cut_0.mcap").write_bytes(data[:cut])
        with pytest.raises(BagError, match=str(d)):
            Bag(d)
        rep = salvage(d)
        with Bag(rep.output) as b:
            got = [t_ns for t, t_ns, _ in b.messages(["/vrpn_mocap/quad/pose"])]
        assert got == times[:len(got)] and len(got) > 400 * cut / len(data) - 40
    # a damaged chunk in the middle: skipped and said, the chunks after it kept (the damage lands
    # inside the records of the chunk nearest the file's middle, found from the file's chunk index)
    mid = tmp_path / "mid"
    mid.mkdir()
    with open(bag / "t_0.mcap", "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    c = min(chunks, key=lambda c: abs(c.chunk_start_offset - len(data) // 2))
    a = c.chunk_start_offset + c.chunk_length // 2
    x = bytearray(data)
    x[a:a + 40] = b"\xee" * 40
    (mid / "mid_0.mcap").write_bytes(bytes(x))
    rep = salvage(mid)
    assert "damaged chunk(s) skipped" in rep.files[0].problem
    with Bag(rep.output) as b:
        got = [t_ns for t, t_ns, _ in b.messages(["/vrpn_mocap/quad/pose"])]
    assert set(got) < set(times) and got[-1] == times[-1] and len(got) > 300
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(3000))
    with pytest.raises(BagError, match="junk"):
        salvage(junk)
    assert not (tmp_path / "junk_salvaged").exists()


def test_bad_bags_give_errors_that_name_the_file(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        Bag(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="empty"):
        Bag(tmp_path / "empty")
    write_bag(tmp_path / "ok", "mcap", n=50)
    with pytest.raises(BagError, match="a storage file, not a bag"):
        Bag(tmp_path / "ok" / "ok_0.mcap")
    # damaged bytes anywhere in a finished file: inside a chunk (caught by its CRC), in the index,
    # at the end
    data = (tmp_path / "ok" / "ok_0.mcap").read_bytes()
    for a in (300, 1500, len(data) - 400, len(data) - 30):
        bad = tmp_path / f"bad{a}"
        bad.mkdir()
        x = bytearray(data)
        x[a:a + 60] = b"\xff" * len(x[a:a + 60])
        (bad / f"bad{a}_0.mcap").write_bytes(bytes(x))
        (bad / "metadata.yaml").write_text((tmp_path / "ok" / "metadata.yaml").read_text()
                                           .replace("ok_0", f"bad{a}_0"))
        with pytest.raises(BagError, match=f"bad{a}"):
            with Bag(bad) as b:
                list(b.messages())
    # the command line: one line naming the file, exit code 2, no traceback, nothing written
    r = subprocess.run([Path(sys.executable).parent / "quadplot", str(tmp_path / "empty")], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and str(tmp_path / "empty") in r.stderr
    assert not (tmp_path / "empty_plots").exists()


def test_a_foreign_type_is_read_from_the_bag_and_an_undecodable_topic_is_named(tmp_path):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    bag = tmp_path / "foreign"
    lab = get_typestore(Stores.ROS2_JAZZY)           # what the lab's own build would have
    lab.register(get_types_from_msg("float64 x\nstring label\n", "lab_msgs/msg/Thing"))
    with BagWriter(bag) as w:
        w.add_topic("/lab/thing", "lab_msgs/msg/Thing", [qos(True, False)],
                    info=TypeInfo("lab_msgs/msg/Thing", "float64 x\nstring label\n", lab.hash_rihs01("lab_msgs/msg/Thing")))
        w.add_topic("/broken", STRING, [qos(True, False)])
        w.add_topic("/vrpn_mocap/quad/pose", POSE, [qos(False, False)])
        w.write("/lab/thing", 10, b"\x00\x01\x00\x00" + struct.pack("<dI", 2.5, 3) + b"ab\x00")
        w.write("/broken", 11, b"\x00\x01\x00\x00\xff\xff")        # a String whose length runs past the end
        w.write("/vrpn_mocap/quad/pose", 12, pose_cdr(1, 12))
    with Bag(bag) as b:
        assert b.topics["/lab/thing"].msgtype == "lab_msgs/msg/Thing"
        thing = b.decode("/lab/thing", next(r for t, _, r in b.messages(["/lab/thing"])))
        assert (thing.x, thing.label) == (2.5, "ab")
        decoded = list(b.decoded())
        assert [t for t, _, _ in decoded] == ["/lab/thing", "/vrpn_mocap/quad/pose"]
        assert any("/broken" in w and str(bag) in w for w in b.warnings)


# --- replay schedule ---------------------------------------------------------------------------

def player_params(**kw) -> PlayerParams:
    base = dict(bag_path="x", rate=1.0, start_offset_s=0.0, topics="all", remap="", loop=False,
                publish_clock=False, clock_period_s=0.01, start_delay_s=0.0, exit_at_end=True, qos_depth=0)
    base.update(kw)
    return PlayerParams(**base)


def test_schedule_keeps_the_recorded_spacing_divided_by_the_rate(tmp_path):
    times = write_bag(tmp_path / "b", "mcap", n=100, period_ns=20_000_000)
    with Bag(tmp_path / "b") as b:
        s = Schedule(b, player_params(rate=2.0, start_offset_s=0.5, topics="/vrpn_mocap/quad/pose",
                                      remap="/vrpn_mocap/quad/pose:=/replay/pose"))
        plan = list(s.one_pass())
    assert [p.t_ns for p in plan] == [t for t in times if t >= times[0] + 500_000_000]
    assert plan[0].due_s == 0.0 and plan[1].due_s == pytest.approx(0.010, abs=1e-12)   # 20 ms / 2
    assert plan[-1].due_s == pytest.approx((times[-1] - times[0] - 5e8) / 1e9 / 2.0)
    assert {p.topic for p in plan} == {"/replay/pose"}
    with Bag(tmp_path / "b") as b:          # progress: a line at 0, 10, ..., 100 % of the played span
        s = Schedule(b, player_params())
        lines = [ln for k, m in enumerate(s.one_pass()) if (ln := s.progress(m.t_ns, k + 1))]
        n = b.message_count
    pct = [int(ln.split("%")[0]) for ln in lines]
    assert len(pct) == 11 and all(10 * k <= v <= 10 * k + 2 for k, v in enumerate(pct)), pct   # 20 ms = 1 %
    assert lines[-1] == f"100 %: {(times[-1] - times[0]) / 1e9:.1f} of {(times[-1] - times[0]) / 1e9:.1f} s " \
                        f"of the bag, {n} messages played"
    with Bag(tmp_path / "b") as b:
        with pytest.raises(BagError, match="/nope"):
            Schedule(b, player_params(topics="/nope"))
        with pytest.raises(BagError, match="past the bag's end"):
            Schedule(b, player_params(start_offset_s=10.0))


def test_player_params_and_recorded_qos():
    from quad_common.config import ConfigError
    with pytest.raises(ConfigError, match="remap"):
        player_params(remap="/a=/b")
    with pytest.raises(ConfigError, match="rate"):
        player_params(rate=0.0)
    assert publisher_qos([qos(False, False)])[:2] == (False, False)
    assert publisher_qos([qos(True, True)])[:2] == (True, True)
    rel, lat, _, note = publisher_qos([qos(True, True), qos(False, False)])
    assert (rel, lat) == (True, False) and "reliable, volatile" in note


def test_the_recorders_progress_reads_the_clock_from_its_cdr_bytes():
    """The recorder's ~/progress is the /clock it last wrote, read from the raw CDR it records; the oracle is
    rclpy's own serializer (both byte orders: big endian built by hand from the little-endian bytes)."""
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from quad_flight_data.bag_node import clock_cdr_ns
    c = Clock()
    c.clock.sec, c.clock.nanosec = 12, 345678901
    raw = serialize_message(c)
    assert clock_cdr_ns(raw) == 12_345_678_901
    big = b"\x00\x00" + raw[2:4] + raw[4:8][::-1] + raw[8:12][::-1]
    assert clock_cdr_ns(big) == 12_345_678_901
    assert clock_cdr_ns(b"\x00\x01\x00\x00") is None and clock_cdr_ns(b"\x00\x07" + raw[2:]) is None


def test_the_recorders_take_period_is_checked_at_construction(tmp_path):
    """take_period_s (one pass over every recorded queue per /clock and at least this often): a negative
    or an absurd period fails loudly with the field and the value; 0 keeps one callback per message."""
    from quad_common.config import ConfigError
    from quad_flight_data.recorder import RecorderParams
    base = dict(bag_path=str(tmp_path / "r"), storage="mcap", compression="none", topics="all",
                exclude_regex="", discovery_period_s=0.5, split_max_duration_s=0.0, split_max_bytes=0,
                flush_period_s=0.2, fsync=False, queue_depth=100, progress_period_s=0.01)
    assert RecorderParams(**base, take_period_s=0.0).take_period_s == 0.0
    assert RecorderParams(**base, take_period_s=0.02).take_period_s == 0.02
    for bad in (-0.01, 5.0):
        with pytest.raises(ConfigError, match=f"take_period_s.*{bad}"):
            RecorderParams(**base, take_period_s=bad)
