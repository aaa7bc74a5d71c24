"""The safety layer over DDS, real processes (own ROS domain each): a flight into the geofence and a flip
in lockstep (simulated time: the figures do not depend on the machine's load), and the bridge's kill in
hardware-in-the-loop with the controller SIGKILLed first (real time, UDP, the emulated stage).
Each prints the figure it measures (pytest -s shows them; docs/design.md has the values)."""
import json
import math
import threading
import time

import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter as ParamMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from helpers import CONFIG, CTRL_FILES, ROOT
from quad_bringup import fly
from quad_bringup.processes import NodeSpec, ProcessGroup
from ros_helpers import BEST_EFFORT, LATCHED, Probe, new_domain_id, ros_env

pytestmark = pytest.mark.timeout(300)
SIM = [CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml"]
HOVER_PER_MOTOR_N = 0.422 * 9.81 / 4


def stamp(m) -> float:
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


class Lockstep:
    """quad_sim (lockstep) + sosm_controller (paper mode, no bridge) + a probe on /clock."""

    def __init__(self, tmp_path):
        self.domain = new_domain_id()
        self.group = ProcessGroup(tmp_path / "logs", ros_env(self.domain))
        self.group.start(NodeSpec("quad_sim", "quad_sim", SIM))
        self.group.start(NodeSpec("sosm_controller", "sosm_controller", CTRL_FILES, {"use_sim_time": "true"}))
        self.probe = p = Probe(self.domain, use_sim_time=True)
        self.poses = p.sub(PoseStamped, "/vrpn_mocap/quad/pose", BEST_EFFORT, keep=10)
        self.trans = p.sub(String, "/sosm_controller/transitions", LATCHED)
        self.requests = p.sub(String, "/sosm_controller/requests", LATCHED)
        # ground truth, every sample: the lockstep does not wait for this probe, and at 10x a reader
        # history of 50 is 50 ms of a stalled test process; 5000 is 50 s of simulated time
        self.odom = p.sub(Odometry, "/quad_sim/odom", 5000)
        self.motors = p.sub(JointState, "/quad_sim/motors", 5000)
        self.pub_pose = p.node.create_publisher(PoseStamped, "command_pose", 10)

    def fly(self):
        p = self.probe
        p.spin_until(lambda: len(self.poses) > 5, 60, "motion capture")
        assert p.call(Trigger, "arm", Trigger.Request()).success
        assert p.call(Trigger, "takeoff", Trigger.Request()).success
        p.spin_until(lambda: self.reason_index("take-off height reached") is not None, 60, "FLYING")

    def reason_index(self, text):
        return next((i for i, t in enumerate(self.trans) if text in t.data), None)

    def transition(self, text):
        """(time, text) of the first transition whose text contains ``text``."""
        t = next(t.data for t in self.trans if text in t.data)
        return float(t.split()[0][2:]), t

    def wait_sim(self, seconds):
        t_end = self.probe.now_s() + seconds
        self.probe.spin_until(lambda: self.probe.now_s() >= t_end, 120, f"{seconds} s of simulated time")

    def command_pose(self, pos):
        p = self.probe
        p.spin_until(lambda: self.pub_pose.get_subscription_count() > 0, 20, "command_pose matched")
        n = len(self.requests)
        m = PoseStamped()
        m.header.stamp = p.node.get_clock().now().to_msg()
        m.header.frame_id = "world"
        m.pose.position.x, m.pose.position.y, m.pose.position.z = pos
        m.pose.orientation.w = 1.0
        self.pub_pose.publish(m)
        p.spin_until(lambda: any(json.loads(r.data)["request"] == "command_pose" for r in self.requests[n:]), 20,
                     "command_pose answered")
        return next(json.loads(r.data) for r in self.requests[n:] if json.loads(r.data)["request"] == "command_pose")

    def set_sim(self, name, value):
        """Set a sim parameter; the simulated time before the request went out (the probe's clock trails
        the sim's: the change took effect after it, however late the answer came)."""
        req = SetParameters.Request(parameters=[ParamMsg(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=list(value)))])
        t_before = self.probe.now_s()
        assert self.probe.call(SetParameters, "/quad_sim/set_parameters", req).results[0].successful
        return t_before

    def close(self):
        self.probe.close()
        self.group.stop_all()


def test_a_flight_into_the_geofence_over_dds(tmp_path):
    """Arena x <= 2.0 m, land beyond 2.3 m, motors off beyond 2.6 m. A setpoint beyond the fence is
    refused; one on the boundary is flown (a 2 m step in paper mode: it overshoots, measured 4.6 cm
    offline, and holds at the boundary); then a 1 N wind pushes it out: it lands, and, still pushed, its
    motors stop. Positions in the transitions are the motion capture's, checked against each bound."""
    ls = Lockstep(tmp_path)
    try:
        ls.fly()
        r = ls.command_pose((2.5, 0.0, 1.0))
        assert not r["ok"] and "leaves the geofence: x = 2.500 m beyond the arena's 2.000 m" in r["message"]
        assert ls.command_pose((2.0, 0.0, 1.0))["ok"]
        t_cmd = ls.probe.now_s()
        ls.wait_sim(8.0)
        xs = [o.pose.pose.position.x for o in ls.odom if stamp(o) > t_cmd]
        overshoot = max(xs) - 2.0
        print(f"fence: overshoot past the soft boundary flown at it (2 m step, paper mode): {overshoot * 100:.1f} cm")
        assert 0.0 < overshoot < 0.1                       # offline: 4.6 cm; the hold stops it well before 2.3 m
        t_hold, hold = ls.transition("holding at the boundary")
        assert "FLYING/NONE -> FLYING/NONE: fence: x = 2.0" in hold
        ls.set_sim("disturbances.force_w_n", (1.0, 0.0, 0.0))
        ls.probe.spin_until(lambda: ls.reason_index("motors off") is not None, 60, "motors off")
        ls.wait_sim(1.0)
        t_land, land = ls.transition("-> LANDING/NONE: fence")
        t_off, off = ls.transition("-> EMERGENCY/NONE: fence")
        assert "beyond the arena's 2.300 m: landing" in land and "beyond the arena's 2.600 m: motors off" in off
        assert t_hold < t_land < t_off
        for t_tr, bound in ((t_land, 2.3), (t_off, 2.6)):
            # ground truth one mocap latency (10 ms) before the transition: at the bound, within the 13 ms
            # sample spacing at the drift speed (< 1 m/s) and the odometry's 10 ms
            x = min((o for o in ls.odom if stamp(o) <= t_tr - 0.01), key=lambda o: t_tr - 0.01 - stamp(o))
            assert x.pose.pose.position.x == pytest.approx(bound, abs=0.03)
        assert max(ls.motors[-1].effort) < 1e-3
    finally:
        ls.close()


def test_a_flip_over_dds_ends_motors_off_within_half_a_second(tmp_path):
    """Hover, then 1 N·m of roll torque through the sim's disturbance parameters (twice the controller's
    torque limit). Stated (test_safety has the budget): the crash detector trips within 0.25 s of the onset,
    every motor is below 1 % of its hover thrust within 0.5 s. Onset: the first ground-truth sample with a
    body rate above 1 rad/s (hover: < 0.1; the disturbance gives ≥ 238 rad/s², so ≤ 5 ms late) minus
    nothing; odometry and motors are sampled every 10 ms."""
    ls = Lockstep(tmp_path)
    try:
        ls.fly()
        ls.wait_sim(1.0)
        t_set = ls.set_sim("disturbances.torque_b_nm", (1.0, 0.0, 0.0))
        ls.probe.spin_until(lambda: ls.reason_index("EMERGENCY") is not None, 60, "EMERGENCY")
        ls.wait_sim(1.0)
        t_crash, crash = ls.transition("EMERGENCY")
        assert "crash: " in crash, crash
        onset = min(stamp(o) for o in ls.odom if stamp(o) > t_set
                    and math.sqrt(sum(v * v for v in (o.twist.twist.angular.x, o.twist.twist.angular.y,
                                                      o.twist.twist.angular.z))) > 1.0)
        off = min(stamp(m) for m in ls.motors if stamp(m) > t_crash and max(m.effort) < 0.01 * HOVER_PER_MOTOR_N)
        print(f"flip: crash onset -> EMERGENCY {t_crash - onset:.3f} s, -> motors < 1 % of hover {off - onset:.3f} s "
              f"({crash.split(': ', 1)[1]})")
        assert 0.0 < t_crash - onset < 0.25
        assert off - onset < 0.5
        assert all(max(m.effort) < 0.01 * HOVER_PER_MOTOR_N for m in ls.motors if stamp(m) > off)
    finally:
        ls.close()


def test_the_bridge_kill_stops_the_stage_with_the_controller_dead(tmp_path):
    """HIL over UDP (direct: no link shaper, one process less on a loaded machine): the flight arms and takes off through the interlocks for real (the bridge's
    vehicle_state: stage heartbeat, ARM acknowledged). In hover the controller is SIGKILLed, then
    ~/kill is called on the bridge. With the controller dead nothing else sends the stage a pulse frame
    (the bridge never resends a command), so minimum pulses at the stage after the request (the stage's
    own ~/stage_pulses) are the kill's: the test waits for them, and for the acknowledged disarm, and
    fails when they do not come. Measured, not judged: request to minimum pulses, as the probe receives
    them (milliseconds idle; a SIGKILLed participant can hold Fast DDS's shared-memory port ~1 s on a
    loaded host, test_teleop_ros)."""
    domain = new_domain_id()
    got: dict = {}

    def kill(group, node):
        def run():
            probe = Probe(domain, "kill_probe")
            try:
                pulses: list = []
                probe.node.create_subscription(Float64MultiArray, "/quad_sim/stage_pulses",
                                               lambda m: pulses.append((time.monotonic(), list(m.data))), 50)
                vs = probe.sub(String, "/vehicle_state", LATCHED, keep=5)
                cli = probe.node.create_client(Trigger, "/quad_bridge/kill")
                probe.spin_until(cli.service_is_ready, 20, "~/kill")
                probe.spin_until(lambda: len(pulses) > 20 and vs, 20, "stage pulses")
                probe.spin(2.0)                                           # hover at 1 m
                got["before"] = json.loads(vs[-1].data)
                group.kill("sosm_controller")
                t_req = time.monotonic()
                fut = cli.call_async(Trigger.Request())
                probe.spin_until(lambda: fut.done() and any(t > t_req and p == [1000.0] * 4 for t, p in pulses), 60,
                                 "minimum pulses at the stage")
                got["latency_s"] = min(t for t, p in pulses if t > t_req and p == [1000.0] * 4) - t_req
                got["answer"] = fut.result().message
                probe.spin_until(lambda: json.loads(vs[-1].data)["stage_armed"] is False, 60, "stage disarmed")
                got["after"] = json.loads(vs[-1].data)
                got["t_kill"] = node.now_s()
                probe.spin(1.5)                                           # it falls; the motors stay off
            except Exception as e:          # reported by the test, not lost in a thread
                got["error"] = repr(e)
            finally:
                probe.close()
                node.mission.failed = "test: controller killed, bridge killed"
        threads.append(threading.Thread(target=run, daemon=True))
        threads[-1].start()

    threads: list[threading.Thread] = []
    out = tmp_path / "hil"
    # a hover longer than the flight's wall timeout: the mission must not move on (and see the dead node)
    # before the kill's thread has done, however slowly a loaded host runs it; the thread ends the flight
    mission = tmp_path / "hover.yaml"
    mission.write_text((ROOT / "test" / "missions" / "hil_short.yaml").read_text().replace("hover_s: 3.0", "hover_s: 600.0"))
    # Tracking mode (what a real flight flies): it leaves the ground within ~0.2 s of the take-off, paper
    # mode (eq. 44's lag) in ~0.7 s, during which a 0.1 s mocap stall of a loaded machine is motors off.
    ctrl = [CONFIG / "controller_tracking_75hz.yaml"]
    s = fly.fly(out, SIM, ctrl, mission, domain_id=domain, wall_timeout_s=180.0, progress=False, hil=fly.HilSpec(link="udp", shaper=False), on_flying=kill)
    for t in threads:
        t.join(60)                  # its last writes before the flight's end (it sets mission.failed last)
    assert "error" not in got, got["error"]
    assert "latency_s" in got, s["reason"]
    print(f"kill: request -> minimum pulses at the stage {got['latency_s'] * 1e3:.1f} ms (controller SIGKILLed first)")
    # the take-off went through the vehicle interlocks: the stage armed (acknowledged) before it
    assert got["before"]["stage_armed"] is True and got["before"]["killed"] is False
    assert got["after"]["killed"] is True and got["after"]["stage_armed"] is False      # DISARM acknowledged
    assert s["exit_codes"]["sosm_controller"] == -9
    rec = json.loads((out / "recording.json").read_text())
    late = [r for r in rec["motors"] if r[0] > got["t_kill"] + 0.2]
    assert late and all(max(r[1:]) < 0.01 * HOVER_PER_MOTOR_N for r in late)
    sim = s["diagnostics"]["quad_sim: simulator"]
    assert sim["stage_armed"] == "False" and sim["stage_pulses_us"] == "[1000.0, 1000.0, 1000.0, 1000.0]"
    link = s["diagnostics"]["quad_bridge: link"]
    assert link["killed"] == "True" and int(link["kills"]) == 1
    # The bag replays through the controller core with the same answers to arm and take-off: the
    # recorded vehicle_state goes in at its stamps (without it the replay refuses to arm).
    from quad_bringup import config
    from quad_flight_data.bag_reader import Bag
    from quad_flight_data.rerun import rerun
    rep = rerun(Bag(out / "bag"), config.load_controller(ctrl))
    assert rep.requests >= 2 and rep.requests_changed == [], rep.requests_changed
    assert rep.states_replayed[:4] == ["DISARMED", "ARMED", "TAKING_OFF", "FLYING"]
