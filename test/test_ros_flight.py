"""Real processes over real DDS (own ROS_DOMAIN_ID per test): the mission, the watchdog, bad input.

Tolerances are the offline ones (test_flight_core): the DDS flight runs the same cores in lockstep,
so it must fly the same, and it is also compared with the offline flight directly.
"""
import json
import math
import os
import shutil
import time
import subprocess
import sys

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from helpers import CONFIG, ctrl_params, mission_params, sim_params
from quad_bringup.flight_offline import OfflineFlight
from quad_bringup.processes import NodeSpec, ProcessGroup
from quad_common.stamps import stamp_to_ns
from ros_helpers import BEST_EFFORT, LATCHED, Probe, finite, new_domain_id, ros_env

pytestmark = pytest.mark.timeout(300)


def fly_process(out, domain, config_dir=CONFIG, *extra):
    return subprocess.Popen([sys.executable, "-m", "quad_bringup.cli", "fly", "--out", str(out), "--quiet",
                             "--sim", str(config_dir / "paper_vehicle.yaml"), "--sim", str(config_dir / "sim_flight.yaml"),
                             "--controller", str(config_dir / "controller_flight_75hz.yaml"),
                             "--mission", str(config_dir / "mission.yaml"), "--domain-id", str(domain), *extra],
                            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def procs_using(path: str) -> list[str]:
    found = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if path in cmd:
                found.append(f"{pid}: {cmd}")
    return found


@pytest.fixture(scope="module")
def offline():
    f = OfflineFlight(sim_params(), ctrl_params())
    return {p["name"]: p for p in f.fly_mission(mission_params()).summary()["phases"]}


def test_mission_over_dds_in_lockstep(tmp_path, offline):
    cfg = tmp_path / "config"
    shutil.copytree(CONFIG, cfg)           # a unique path: lets us look for left-over processes
    out = tmp_path / "flight"
    p = fly_process(out, new_domain_id(), cfg)
    stdout, stderr = p.communicate(timeout=280)
    assert p.returncode == 0, stdout + stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["result"] == "success"
    ph = {x["name"]: x for x in s["phases"]}
    assert ph["hover"]["rms_m"] < 0.03
    for name in ("waypoint_1", "waypoint_2", "waypoint_3", "waypoint_4", "to_circle"):
        assert ph[name]["final_m"] < 0.05, (name, ph[name])
    assert ph["circle"]["rms_m"] < 0.30
    # Same cores, same seeded sensor, lockstep: the DDS flight matches the offline one to ~1 cm where
    # the reference is smooth or settled. What differs is when the mission client, on /clock, sends
    # each setpoint (a few ms to tens of ms under load), which moves the RMS over a 1 m step by a
    # few cm, so steps are compared by their settled error.
    assert ph["hover"]["rms_m"] == pytest.approx(offline["hover"]["rms_m"], abs=0.01)
    # The circle is measured against the mission's own clock; its command_trajectory reaches the
    # controller 10-50 ms later than offline, at 0.26 m/s that is up to ~1.3 cm (seen: 0.190-0.199 m).
    assert ph["circle"]["rms_m"] == pytest.approx(offline["circle"]["rms_m"], abs=0.025)
    for name in ("waypoint_1", "waypoint_2", "waypoint_3", "waypoint_4"):
        assert ph[name]["final_m"] == pytest.approx(offline[name]["final_m"], abs=0.01), name
    assert all(code is not None for code in s["exit_codes"].values())
    assert not procs_using(str(cfg)), "processes left behind"
    for f in ("path_3d.png", "position.png", "attitude.png", "commands.png", "motors.png", "sliding.png"):
        assert (out / f).stat().st_size > 10000
    rec = json.loads((out / "recording.json").read_text())
    assert all(finite(*c[1:]) for c in rec["cmd"])
    diag = s["diagnostics"]["sosm_controller: flight"]
    assert int(diag["rejected_non_finite"]) == 0 and int(diag["accepted"]) > 3000
    assert "mission: success" in stdout


def test_tracking_mode_mission_over_dds(tmp_path):
    """The node in tracking mode (its parameters declared from the same dataclasses, mode and
    tracking.* included): the standard mission succeeds and its slow circle, which paper mode flies
    at ~19 cm RMS (eq. 38 lags), is flown within 3 cm (measured 1.6 cm over DDS, 1.5 cm offline)."""
    out = tmp_path / "flight"
    p = subprocess.Popen([sys.executable, "-m", "quad_bringup.cli", "fly", "--out", str(out), "--quiet", "--no-record",
                          "--controller", str(CONFIG / "controller_tracking_75hz.yaml")],
                         env=ros_env(new_domain_id()), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = p.communicate(timeout=280)
    assert p.returncode == 0, stdout + stderr
    s = json.loads((out / "summary.json").read_text())
    ph = {x["name"]: x for x in s["phases"]}
    assert s["result"] == "success" and ph["circle"]["rms_m"] < 0.03, ph["circle"]
    for name in ("waypoint_1", "waypoint_2", "waypoint_3", "waypoint_4"):
        assert ph[name]["final_m"] < 0.03, (name, ph[name])


def test_watchdog_brings_the_vehicle_down_when_motion_capture_stops(tmp_path):
    """The sim stops publishing at t = 90 s of simulated time (an outage window; lockstep runs faster
    than the probe's service calls, so the take-off must be well clear of it: at 30 s, the lockstep at 5-8x
    reached the outage during the take-off in a clean-clone run), hovering at 1 m.
    The controller must go LEVEL_HOLD, DESCEND, MOTORS_OFF at the configured ages of the last
    sample (± one watchdog period and one sample period), and the vehicle end on the ground, motors
    stopped, within 1 m of where it was (no attitude feedback: see test_flight_core)."""
    domain = new_domain_id()
    g = ProcessGroup(tmp_path / "logs", ros_env(domain))
    g.start(NodeSpec("quad_sim", "quad_sim", [CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml"],
                     {"mocap.outage_start_s": "90.0", "mocap.outage_duration_s": "1000.0"}))
    g.start(NodeSpec("sosm_controller", "sosm_controller", [CONFIG / "controller_flight_75hz.yaml",
                                                           CONFIG / "controller_sim.yaml"],
                     {"use_sim_time": "true"}))
    probe = Probe(domain, use_sim_time=True)
    try:
        poses = probe.sub(PoseStamped, "/vrpn_mocap/quad/pose", BEST_EFFORT)
        trans = probe.sub(String, "/sosm_controller/transitions", LATCHED)
        odom = probe.sub(Odometry, "/quad_sim/odom", 10)
        motors = probe.sub(JointState, "/quad_sim/motors", 10)
        probe.sub(Clock, "/clock", 10)
        probe.spin_until(lambda: len(poses) > 5, 60, "motion capture")
        assert probe.call(Trigger, "arm", Trigger.Request()).success
        assert probe.call(Trigger, "takeoff", Trigger.Request()).success
        probe.spin_until(lambda: any("FLYING/NONE: take-off height reached" in t.data for t in trans), 60, "FLYING")
        probe.spin_until(lambda: any("MOTORS_OFF" in t.data for t in trans), 120, "motors off")
        times = {}
        for t in trans:
            ts = float(t.data.split()[0][2:])
            for stage in ("LEVEL_HOLD", "DESCEND", "MOTORS_OFF"):
                if "-> " in t.data and t.data.split("-> ")[1].startswith(("FLYING/" + stage, "DISARMED/" + stage)):
                    times.setdefault(stage, ts)
        # then 2 s of simulated time (a fall from 1 m takes 0.45 s), counted on the ground truth's stamps
        probe.spin_until(lambda: odom and motors and min(stamp_to_ns(odom[-1].header.stamp),
                                                       stamp_to_ns(motors[-1].header.stamp))
                         >= (times["MOTORS_OFF"] + 2.0) * 1e9, 120, "2 s after motors off")
        last = max(p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in poses)
        p = ctrl_params().supervisor
        # Never early, and in order. How late: a watchdog tick runs when the controller gets the CPU, and
        # during the outage the sim does not wait for it (it pumps 2 ms a sample period), so on a busy
        # host a tick can land 40 ms of simulated time late (seen: LEVEL_HOLD at 0.141 s). The exact ages
        # (± one watchdog period and one sample period) are the core's, pinned in test_flight_core.
        limits = (("LEVEL_HOLD", p.level_after_s), ("DESCEND", p.descend_after_s), ("MOTORS_OFF", p.motors_off_after_s))
        for stage, limit in limits:
            assert times[stage] - last >= limit - 1 / 75 - 1e-3, (stage, times, last)
        assert times["LEVEL_HOLD"] < times["DESCEND"] < times["MOTORS_OFF"], times
        z = odom[-1].pose.pose.position
        assert abs(z.z) < 1e-6 and math.hypot(z.x, z.y) < 1.0
        assert max(motors[-1].effort) < 1e-3
        assert any("DISARMED/MOTORS_OFF" in t.data for t in trans)
    finally:
        probe.close()
        g.stop_all()


def _shifted(stamp, dt_s: float):
    ns = max(0, stamp.sec * 1_000_000_000 + stamp.nanosec + round(dt_s * 1e9))
    out = type(stamp)()
    out.sec, out.nanosec = divmod(ns, 1_000_000_000)
    return out


def test_bad_input_is_rejected_counted_and_the_flight_goes_on(tmp_path):
    """While the mission flies, another publisher sends NaN poses, non-unit quaternions, old and
    repeated stamps, stamps 2 s off the clock, a wrong frame_id and bytes that are no PoseStamped (the controller
    takes the mocap topics as CDR bytes, quad_common.cdr) on the mocap topics. The controller must reject and count
    each, never publish a non-finite command, and the mission must still succeed."""
    domain = new_domain_id()
    out = tmp_path / "flight"
    fly = fly_process(out, domain)
    probe = Probe(domain, "saboteur", use_sim_time=True)
    sent = {"non_finite": 0, "bad_quaternion": 0, "stale_stamp": 0, "repeated_stamp": 0, "wrong_frame": 0,
            "stamp_offset": 0, "malformed": 0}
    try:
        pub = probe.node.create_publisher(PoseStamped, "/vrpn_mocap/quad/pose", BEST_EFFORT)
        tw_pub = probe.node.create_publisher(TwistStamped, "/vrpn_mocap/quad/twist", BEST_EFFORT)
        repeat = []

        def echo(m):
            # A repeated stamp: the sim's own pose sent again the moment it arrives here, so that it
            # reaches the controller right after the original (later, it would count as stale).
            if repeat:
                repeat.pop()
                pub.publish(m)
                sent["repeated_stamp"] += 1
        probe.node.create_subscription(PoseStamped, "/vrpn_mocap/quad/pose", echo, BEST_EFFORT)
        poses = probe.sub(PoseStamped, "/vrpn_mocap/quad/pose", BEST_EFFORT, keep=20)

        def newest_good(msgs):
            # this probe hears its own copies too: the sim's poses are the world-frame, finite, unit ones
            def ok(m):
                o, x = m.pose.orientation, m.pose.position
                return m.header.frame_id == "world" and all(map(math.isfinite, (x.x, x.y, x.z))) \
                    and abs(o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z - 1.0) < 1e-6
            return max((m for m in msgs if ok(m)), key=lambda m: (m.header.stamp.sec, m.header.stamp.nanosec),
                       default=None)
        state = probe.sub(String, "/flight_state", LATCHED)
        counted: dict[str, int] = {}

        def on_diag(m):
            for st in m.status:
                if st.name.startswith("sosm_controller"):
                    counted.update({kv.key[9:]: int(kv.value) for kv in st.values if kv.key.startswith("rejected_")})
                    counted.update({"malformed": int(kv.value) for kv in st.values if kv.key == "malformed_poses"})
        probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)

        def confirmed(kind: str) -> bool:
            if kind == "repeated_stamp":
                return counted.get("repeated_stamp", 0) + counted.get("stale_stamp", 0) >= 2
            return counted.get(kind, 0) >= 1
        probe.spin_until(lambda: state and state[-1].data == "FLYING", 120, "FLYING")
        # Paced by the flight, not by the wall: one bad message per 0.2 s of simulated time (5 Hz, a
        # fifteenth of the mocap's 75 Hz, so the good poses still carry the flight), starting 2 s
        # after FLYING. The lockstep runs 2-11x faster than real time depending on the host and its
        # load; a wall-time pace either missed the whole FLYING phase (51 s simulated, ~4.6 s wall on a
        # fast host) or flooded the mocap topic on a slow one.
        next_s = probe.now_s() + 2.0
        ended = "the 1000 rounds"
        for k in range(1000):
            probe.spin_until(lambda: probe.now_s() >= next_s or state[-1].data != "FLYING", 60, "simulated time")
            next_s = probe.now_s() + 0.2
            if state[-1].data != "FLYING" or (k >= 40 and all(confirmed(x) for x in sent)):
                ended = f"round {k} at t={probe.now_s():.2f} s: state {state[-1].data}, counted {counted}"
                break
            kind = list(sent)[k % len(sent)]
            if k >= 40 and confirmed(kind):
                continue
            good = newest_good(poses)
            if good is None:
                continue
            m = PoseStamped()
            m.header.frame_id = "world"
            m.header.stamp = good.header.stamp
            m.pose = good.pose
            if kind == "non_finite":
                m.pose.position.x = float("nan")
            elif kind == "bad_quaternion":
                m.pose.orientation.w, m.pose.orientation.x = 2.0, 0.0
            elif kind == "stale_stamp":
                # older than the last accepted pose, within input.max_stamp_offset_s of the clock
                m.header.stamp = _shifted(good.header.stamp, -0.2)
            elif kind == "stamp_offset":
                # 2 s off the controller's clock: refused as such before the order is looked at
                m.header.stamp = _shifted(good.header.stamp, -2.0)
            elif kind == "wrong_frame":
                m.header.frame_id = "map"
            elif kind == "repeated_stamp":
                repeat.append(1)          # sent by echo() on the next sim pose
                continue
            elif kind == "malformed":
                # a header whose frame id runs past the end: what a truncated or foreign writer would send
                # (rmw_fastrtps drops it for a typed subscriber; the controller's raw one must refuse it)
                pub.publish(serialize_message(m)[:30])
                sent[kind] += 1
                continue
            pub.publish(m)
            t = TwistStamped()
            t.header = m.header
            t.twist.linear.x = float("nan") if kind == "non_finite" else 0.0
            tw_pub.publish(t)
            sent[kind] += 1
    finally:
        probe.close()
    stdout, stderr = fly.communicate(timeout=280)
    assert fly.returncode == 0, stdout + stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["result"] == "success"
    diag = s["diagnostics"]["sosm_controller: flight"]
    for kind, n in sent.items():
        assert n > 0, (kind, sent, ended)
        if kind == "repeated_stamp":
            # The echoed copy races the sim's next pose (lockstep publishes it ~2 ms after the
            # command): before it, the copy is a repeated stamp; after it, a stale one (2 of 2 clean-
            # clone runs on 2 cores); found in the queue together with the original, the original is
            # superseded by it. Either way one of the two is rejected; the core tests pin each reason.
            assert int(diag["rejected_repeated_stamp"]) + int(diag["rejected_stale_stamp"]) \
                + int(diag["rejected_superseded"]) >= 2, diag
            continue
        # Best effort on localhost: nearly all arrive; a copy that overtakes its original makes the
        # original the repeated one - either way one of the two is rejected.
        if kind == "malformed":
            assert int(diag["malformed_poses"]) >= 1, diag
            # the mission client takes the mocap pose as bytes too: it counts what it could not decode
            assert s["malformed_telemetry"] >= 1, s["malformed_telemetry"]
            continue
        assert int(diag[f"rejected_{kind}"]) >= 1, (kind, diag)
    rec = json.loads((out / "recording.json").read_text())
    assert rec["cmd"] and all(finite(*c[1:]) for c in rec["cmd"])


def test_ctrl_c_tears_everything_down(tmp_path):
    """Ctrl-C (SIGINT) in the middle of a mission: quadfly fly stops its nodes, writes what it has,
    exits non-zero, and leaves no process behind."""
    import signal
    cfg = tmp_path / "config"
    shutil.copytree(CONFIG, cfg)
    out = tmp_path / "flight"
    p = fly_process(out, new_domain_id(), cfg)
    deadline = time.monotonic() + 60
    while not (out / "logs" / "sosm_controller.log").exists() or \
            "takeoff: accepted" not in (out / "logs" / "sosm_controller.log").read_text():
        assert time.monotonic() < deadline and p.poll() is None, "mission did not start"
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode != 0
    s = json.loads((out / "summary.json").read_text())
    assert s["result"] == "failed" and s["reason"] == "interrupted"
    assert not procs_using(str(cfg)), "processes left behind"
