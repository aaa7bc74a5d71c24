"""ROS 2 clients of the suite, the only file of quad_bringup that touches rclpy and messages:

* ``MissionNode`` flies a ``Mission`` through the controller's services and setpoint topics and
  records what happened;
* ``LatencyProbe`` measures pose-to-command latency through a running controller node.

It runs on the simulator's /clock in lockstep (``use_sim_time``), so its phases are timed in
simulated seconds, like the vehicle.
"""
from __future__ import annotations

import json
import math
import threading
import time

import rclpy
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Transform, Twist, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from quad_common.hot_path_node import HotPath
from quad_common import cdr
from quad_common.executor_node import make_executor
from quad_common.ros_node import (LATCHED_QOS, MOCAP_QOS, NeverExecuted, latched_qos, quiet_subscription, set_stamp,
                                  stamp_to_s, take_queued)
from quad_common.stamps import sec_ns_to_s

from .mission import Action, Mission

SERVICES = ("arm", "disarm", "takeoff", "land", "emergency_stop")


def _spin_once(node, timeout_sec: float) -> None:
    """spin_once, with Ctrl-C always surfacing as KeyboardInterrupt: rclpy's SIGINT handler shuts the
    context down, and a spin in progress then raises ExternalShutdownException or RCLError
    ("context is not valid") before Python's KeyboardInterrupt arrives.

    A node with an ``executor_`` of its own (MissionNode) spins that one: ``rclpy.spin_once`` adds the
    node to the global executor and removes it again at every call (a wake-up of its own each time)."""
    try:
        ex = getattr(node, "executor_", None)
        if ex is not None:
            ex.spin_once(timeout_sec=timeout_sec)
        else:
            rclpy.spin_once(node, timeout_sec=timeout_sec)
    except ExternalShutdownException:
        raise KeyboardInterrupt from None
    except Exception:
        if rclpy.ok():
            raise
        raise KeyboardInterrupt from None


def ros_init() -> None:
    """rclpy for the orchestrator's own clients (the nodes under test are separate processes)."""
    rclpy.init(args=[])


def ros_ok() -> bool:
    return rclpy.ok()


def ros_shutdown() -> None:
    rclpy.try_shutdown()


def _duration(t_s: float) -> Duration:
    d = Duration()
    set_stamp(d, t_s)
    return d


def controller_wake_us(params_files, wakes: int = 1000, reps: int = 7) -> dict:
    """What one wake-up of an executor costs the controller node (built here, in this process, from
    ``params_files``): a guard condition triggered and spun ``wakes`` times, median of ``reps``; rclpy's
    default executor with its QoS-event waitables and without them (what they cost), and the suite's
    LeanExecutor (quad_common.executor_node). No DDS traffic: the executor's own Python."""
    import statistics

    from rclpy.executors import SingleThreadedExecutor

    from quad_common.executor_node import LeanExecutor

    from quad_sosm_control.controller_node import ControllerNode
    args = ["quadfly_bench", "--ros-args"] + [a for f in params_files for a in ("--params-file", str(f))]
    rclpy.init(args=args)
    try:
        node = ControllerNode()
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        gc = node.create_guard_condition(lambda: None)
        waitables = list(node.waitables)

        lean = LeanExecutor()

        def run(executor=ex) -> float:
            t0 = time.perf_counter()
            for _ in range(wakes):
                gc.trigger()
                executor.spin_once(timeout_sec=1.0)
            return (time.perf_counter() - t0) / wakes * 1e6
        run()
        full, bare, leans = [], [], []
        for _ in range(reps):       # interleaved: a load that changes during the run hits all alike
            full.append(run())
            for w in waitables:
                node.remove_waitable(w)
            bare.append(run())
            for w in waitables:
                node.add_waitable(w)
            ex.remove_node(node)
            lean.add_node(node)
            run(lean)
            leans.append(run(lean))
            lean.remove_node(node)
            ex.add_node(node)
        ex.remove_node(node)
        lean.shutdown()
        node.destroy_node()
        return {"controller_wake_us": statistics.median(full), "controller_wake_no_waitables_us": statistics.median(bare),
                "controller_wake_lean_us": statistics.median(leans),
                "controller_waitables": len(waitables), "controller_subscriptions": len(list(node.subscriptions)),
                "controller_services": len(list(node.services))}
    finally:
        rclpy.try_shutdown()


class LatencyProbe(Node):
    """Publishes pose+twist at ``rate_hz`` (wall clock) like vrpn_mocap and times each command_wrench
    that carries the stamp of one of them: latency = receipt - publication, on this process's clock.

    ``lean`` (the default): the commands are taken by a hot-path thread of their own (quad_common.hot_path,
    as the controller takes its poses), so that the figure is the controller's and the two DDS hops, not
    this probe's executor wake-up (~0.1 ms of Python for its wait set). ``lean=False``: the command goes
    through this node's executor, as every probe before 2026-12-22 measured it."""

    def __init__(self, rigid_body: str, rate_hz: float, lean: bool = True):
        super().__init__("quadfly_latency_probe")
        base = f"/vrpn_mocap/{rigid_body}"
        self._lock = threading.Lock()      # self.sent: written by the timer, read by the hot path
        self.pub_pose = self.create_publisher(PoseStamped, f"{base}/pose", MOCAP_QOS)
        self.pub_twist = self.create_publisher(TwistStamped, f"{base}/twist", MOCAP_QOS)
        self._world_header = cdr.header_prefix(0, 0, "world")
        self.hot = None
        if lean:
            self.hot = HotPath(self, self._lock, "probe_hot_path")
            self.hot.subscribe(WrenchStamped, "command_wrench", 50, self._on_cmds, raw=True)
        else:
            self.create_subscription(WrenchStamped, "command_wrench", self._on_cmd, 50)
        self.clients_ = {n: self.create_client(Trigger, n) for n in ("arm", "takeoff")}
        self.sent: dict[tuple[int, int], float] = {}
        self.latencies_s: list[float] = []
        self.state = "UNKNOWN"
        self.create_subscription(String, "flight_state", self._on_state, LATCHED_QOS)
        self.period_s = 1.0 / rate_hz
        self._timer = self.create_timer(self.period_s, self._publish)
        if self.hot is not None:
            self.hot.start()

    def destroy_node(self) -> None:
        if self.hot is not None:
            self.hot.stop()
        super().destroy_node()

    def _on_state(self, m: String) -> None:
        self.state = m.data

    def _publish(self) -> None:
        """A pose and its twist, as CDR bytes (quad_common.cdr): vrpn_mocap is C++, its publish costs ~10 us,
        and a probe's own message conversion (~0.2 ms cold) would delay the twist the command waits for."""
        sec, ns = divmod(self.get_clock().now().nanoseconds, 1_000_000_000)
        head = cdr.with_stamp(self._world_header, sec, ns)
        pose = cdr.encode_stamped_prefixed(head, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
        twist = cdr.encode_stamped_prefixed(head, (0.0,) * 6)
        with self._lock:
            self.sent[(sec, ns)] = time.perf_counter()
        self.pub_pose.publish(pose)
        self.pub_twist.publish(twist)

    def _on_cmd(self, m: WrenchStamped, t_rx: float | None = None) -> None:
        t_rx = time.perf_counter() if t_rx is None else t_rx
        with self._lock:
            t0 = self.sent.pop((m.header.stamp.sec, m.header.stamp.nanosec), None)
        if t0 is not None:
            self.latencies_s.append(t_rx - t0)

    def _on_cmds(self, batch: list) -> None:
        """The hot path's batch of CDR bytes (under self._lock already): one receive time, taken first, for all."""
        t_rx = time.perf_counter()
        for buf, _ in batch:
            sec, ns, *_ = cdr.decode_wrench_stamped(buf)
            t0 = self.sent.pop((sec, ns), None)
            if t0 is not None:
                self.latencies_s.append(t_rx - t0)

    def measure(self, samples: int, timeout_s: float = 120.0) -> list[float]:
        """Arm and take off (so that the full SOSM step runs), then collect ``samples`` latencies."""
        end = time.monotonic() + timeout_s
        while not all(c.service_is_ready() for c in self.clients_.values()) or self.state == "UNKNOWN":
            _spin_once(self, timeout_sec=0.05)
            if time.monotonic() > end:
                raise TimeoutError("controller not ready")
        for name in ("arm", "takeoff"):
            _spin_once(self, timeout_sec=0.5)
            fut = self.clients_[name].call_async(Trigger.Request())
            while not fut.done():
                _spin_once(self, timeout_sec=0.05)
        with self._lock:
            self.latencies_s.clear()
        if self.hot is None:
            while len(self.latencies_s) < samples and time.monotonic() < end:
                _spin_once(self, timeout_sec=0.05)
        else:
            # No executor while measuring: this thread publishes on its own schedule and sleeps (the GIL
            # released) between samples, so the hot path's receive never waits for a wait-set rebuild here.
            self._timer.cancel()
            t_next = time.perf_counter()
            while len(self.latencies_s) < samples and time.monotonic() < end:
                if not rclpy.ok():
                    raise KeyboardInterrupt
                self._publish()
                t_next += self.period_s
                time.sleep(max(0.0, t_next - time.perf_counter()))
        with self._lock:
            return list(self.latencies_s[:samples])



class MissionNode(Node):
    def __init__(self, mission: Mission, rigid_body: str, sim_node: str = "quad_sim",
                 controller_node: str = "sosm_controller", use_sim_time: bool = True, expect_vehicle: bool = False):
        """``expect_vehicle``: a bridge flies the vehicle (HIL): arm only once the controller's ~/preflight
        passes (its view of the bridge's vehicle_state: the stage beats), take off only once every row
        passes (the stage has acknowledged ARM). The controller's own view, not this node's copy of
        vehicle_state: the two subscriptions match at different moments (seen: arm refused, "no
        vehicle_state received", while this node had one)."""
        super().__init__("quadfly_mission", parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])
        self.mission = mission
        self._twist_topic = f"/vrpn_mocap/{rigid_body}/twist"
        self._controller_name = controller_node
        self._controller_diag = f"{controller_node}: flight"
        self.clients_ = {n: self.create_client(Trigger, n) for n in SERVICES}
        self.pub_pose = self.create_publisher(PoseStamped, "command_pose", 10)
        self.pub_traj = self.create_publisher(MultiDOFJointTrajectory, "command_trajectory", 10)
        self.state = "UNKNOWN"
        self.truth = None                   # ground truth: position (ENU), attitude, stamp
        self.truth_q = None
        self.truth_t = None
        self.last_mocap_t = -math.inf       # stamp of the newest pose seen on the mocap topic
        self.last_mocap_rx = -math.inf      # and when it arrived here (its stamp may be on the mocap PC's clock)
        self.last_command_t = -math.inf     # stamp of the newest command: the pose the controller used
        self.rec = {"odom": [], "ref": [], "cmd": [], "state": [], "motors": []}
        self.create_subscription(String, "flight_state", self._on_state, LATCHED_QOS)
        # The 75 Hz telemetry without QoS-event handlers (two waitables each in every wake-up's wait set;
        # the publishers' side still warns). Ground truth, mocap, commands, reference, motors (425
        # messages per simulated second) stay out of the executor's wait set and are taken in one pass per
        # wake-up of fly()'s loop (take_telemetry; it wakes at least at every /clock): an executor
        # wake-up per message was most of this client's CPU, and with one callback per spin_once the
        # odometry alone fell behind its publisher's KEEP_LAST 10 on a loaded host (gaps of 0.15 s seen).
        # Taken as CDR bytes (quad_common.cdr): rclpy's conversion of them, an Odometry's two covariance
        # arrays above all, was then most of what was left (docs/benchmarks.md, "Where the lockstep
        # mission's time goes").
        quiet = {"event_callbacks": quiet_subscription()}
        passive = {"event_callbacks": quiet_subscription(), "callback_group": NeverExecuted(), "raw": True}
        self.malformed_telemetry = 0
        self._telemetry = [
            (self.create_subscription(Odometry, f"/{sim_node}/odom", self._on_odom, 50, **passive), self._on_odom),
            (self.create_subscription(PoseStamped, f"/vrpn_mocap/{rigid_body}/pose", self._on_mocap, MOCAP_QOS,
                                      **passive), self._on_mocap),
            (self.create_subscription(WrenchStamped, "command_wrench", self._on_cmd, 50, **passive), self._on_cmd),
            (self.create_subscription(PoseStamped, f"/{controller_node}/reference", self._on_ref, 50, **passive),
             self._on_ref),
            (self.create_subscription(JointState, f"/{sim_node}/motors", self._on_motors, 50, **passive),
             self._on_motors)]
        self.create_subscription(String, f"/{controller_node}/transitions", self._on_transition, latched_qos(50))
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10, **quiet)
        self.expect_vehicle = expect_vehicle
        self.preflight_cli = self.create_client(Trigger, f"/{controller_node}/preflight")
        self._preflight = (False, False)          # (arming would pass, take-off would pass)
        self._preflight_next = -math.inf          # wall time of the next ~/preflight call
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.transitions: list[str] = []
        self.pending = 0
        self.executor_ = make_executor()       # its own: see _spin_once
        self.executor_.add_node(self)

    def destroy_node(self):
        # release the executor's hold first (sim_node._spin: a node still in a wait set)
        if self.executor_ is not None:
            self.executor_.remove_node(self)
            self.executor_.shutdown(timeout_sec=1.0)
            self.executor_ = None
        return super().destroy_node()

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # --- recording ----------------------------------------------------------------------------
    def take_telemetry(self) -> None:
        """Every message the passive subscriptions hold, each topic in order (see __init__)."""
        for sub, cb in self._telemetry:
            for buf, _ in take_queued(sub, raw=True):
                try:
                    cb(buf)
                except cdr.CdrError as e:
                    self.malformed_telemetry += 1
                    self.get_logger().warning(f"malformed {sub.topic_name} ignored: {e}", throttle_duration_sec=1.0)

    def _on_state(self, m: String) -> None:
        self.state = m.data
        self.rec["state"].append((self.now_s(), m.data))

    def _on_odom(self, buf: bytes) -> None:
        sec, ns, _frame, _child, p, (qx, qy, qz, qw), _v, _w = cdr.decode_odometry(buf)
        self.truth, self.truth_q, self.truth_t = p, (qw, qx, qy, qz), sec_ns_to_s(sec, ns)
        self.rec["odom"].append((self.truth_t, *p, qw, qx, qy, qz))

    def _on_transition(self, m: String) -> None:
        self.transitions.append(m.data)

    def _on_diag(self, m: DiagnosticArray) -> None:
        for st in m.status:
            self.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}

    def vehicle_ready(self) -> tuple[bool, bool]:
        """(arming would pass, take-off would pass) by the controller's ~/preflight, polled every 0.1 s;
        both true without a bridge."""
        if not self.expect_vehicle:
            return True, True
        if time.monotonic() >= self._preflight_next and self.preflight_cli.service_is_ready():
            self._preflight_next = math.inf          # one call at a time

            def done(f):
                r = f.result()
                self._preflight = (bool(r and r.success),
                                   bool(r and r.success and all(row["ok"] for row in json.loads(r.message))))
                self._preflight_next = time.monotonic() + 0.1
            self.preflight_cli.call_async(Trigger.Request()).add_done_callback(done)
        return self._preflight

    def _on_mocap(self, buf: bytes) -> None:
        sec, ns, *_ = cdr.decode_pose_stamped(buf)
        self.last_mocap_t = sec_ns_to_s(sec, ns)
        self.last_mocap_rx = self.now_s()

    def _on_cmd(self, buf: bytes) -> None:
        sec, ns, _frame, force, torque = cdr.decode_wrench_stamped(buf)
        self.last_command_t = sec_ns_to_s(sec, ns)
        self.rec["cmd"].append((self.last_command_t, force[2], *torque))

    def _on_ref(self, buf: bytes) -> None:
        sec, ns, _frame, p, _q = cdr.decode_pose_stamped(buf)
        self.rec["ref"].append((sec_ns_to_s(sec, ns), *p))

    def _on_motors(self, buf: bytes) -> None:
        sec, ns, _frame, _names, _pos, _vel, effort = cdr.decode_joint_state(buf)
        self.rec["motors"].append((sec_ns_to_s(sec, ns), *effort))

    # --- actions ------------------------------------------------------------------------------
    def recorder_missing(self, topics) -> list[str]:
        """Of ``topics``, those the recorder (its /diagnostics) has not yet recorded a message of."""
        rec = next((kv for name, kv in self.diagnostics.items() if name.startswith("quad_recorder")), {})
        return [t for t in topics if int(rec.get(f"count {t}", "0")) == 0]

    def wait_ready(self, timeout_s: float, recorder_topics=()) -> str | None:
        """Wait (wall time) for the controller's services and the first flight state, and, when
        ``recorder_topics`` are given, until the recorder has messages of each (so that the bag holds
        the flight from before arming: what a replay through the controller needs)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            _spin_once(self, timeout_sec=0.1)
            self.take_telemetry()
            # the setpoint topics too: a command_pose published before discovery matched it is lost (seen
            # with two flights and another suite on 2 cores: a waypoint never flown)
            if (self.state != "UNKNOWN" and all(c.service_is_ready() for c in self.clients_.values())
                    and self.pub_pose.get_subscription_count() > 0 and self.pub_traj.get_subscription_count() > 0
                    and not self.recorder_missing(recorder_topics) and self._twists_reach_controller()):
                return None
        missing = [n for n, c in self.clients_.items() if not c.service_is_ready()]
        missing += [t for t, p in (("command_pose", self.pub_pose), ("command_trajectory", self.pub_traj))
                    if p.get_subscription_count() == 0]
        return f"controller not ready after {timeout_s} s (services or topics missing: {missing or 'none'}, " \
               f"flight state {self.state}, recorder lacks {self.recorder_missing(recorder_topics) or 'nothing'})"

    def _twists_reach_controller(self) -> bool:
        """Where the motion capture streams twists, the controller has taken one (its /diagnostics): with
        velocity_source auto it decides between twists and pose differences while disarmed, and under load
        the sim's twist publisher (created at its first sample, as vrpn_mocap does) matched the controller
        only after the mission had armed it (seen: a 120 Hz server flown on pose differences)."""
        if self.last_mocap_rx == -math.inf:
            return False                       # mocap not flowing yet: a twist publisher may still come
        if self.count_publishers(self._twist_topic) == 0:
            return True                        # a server without velocities
        if not any(i.node_name == self._controller_name for i in self.get_subscriptions_info_by_topic(self._twist_topic)):
            return True                        # a controller on pose differences only
        try:
            return int(self.diagnostics.get(self._controller_diag, {}).get("twists", "0")) > 0
        except ValueError:
            return False

    def execute(self, a: Action, now_s: float) -> None:
        """Setpoints are stamped ``now_s``, the moment the mission began their phase (a trajectory starts
        at its stamp: the mission's reference and the controller's then share their t = 0)."""
        if a.kind in SERVICES:
            fut = self.clients_[a.kind].call_async(Trigger.Request())
            self.pending += 1

            def done(f, a=a):
                self.pending -= 1
                r = f.result()
                self.mission.result(a, bool(r and r.success), r.message if r else "no response")
            fut.add_done_callback(done)
        elif a.kind == "pose":
            m = PoseStamped()
            set_stamp(m.header.stamp, now_s)
            m.header.frame_id = "world"
            m.pose.position.x, m.pose.position.y, m.pose.position.z = a.pos_enu
            m.pose.orientation.w = 1.0
            self.pub_pose.publish(m)
        elif a.kind == "trajectory":
            m = MultiDOFJointTrajectory()
            set_stamp(m.header.stamp, now_s)
            m.header.frame_id = "world"
            m.joint_names = ["base_link"]
            for k, (t, p, v) in enumerate(zip(a.times_s, a.points_enu, a.vels_enu)):
                pt = MultiDOFJointTrajectoryPoint()
                tr = Transform()
                tr.translation.x, tr.translation.y, tr.translation.z = p
                tr.rotation.w = 1.0
                tw = Twist()
                tw.linear.x, tw.linear.y, tw.linear.z = v
                pt.transforms, pt.velocities, pt.time_from_start = [tr], [tw], _duration(t)
                if a.accs_enu:
                    ta = Twist()
                    ta.linear.x, ta.linear.y, ta.linear.z = a.accs_enu[k]
                    pt.accelerations = [ta]
                m.points.append(pt)
            self.pub_traj.publish(m)
        else:
            raise ValueError(a.kind)

    def fly(self, wall_timeout_s: float, step_s: float = 0.01, progress=None) -> None:
        """Step the mission every ``step_s`` of simulated time until it ends or the wall timeout."""
        deadline = time.monotonic() + wall_timeout_s
        next_t = -math.inf
        phase = None
        while not (self.mission.done or self.mission.failed):
            if time.monotonic() > deadline:
                self.mission.failed = f"mission not finished within {wall_timeout_s} s of wall time"
                break
            _spin_once(self, timeout_sec=0.01)
            self.take_telemetry()
            now = self.now_s()
            if now < next_t or self.truth is None:
                continue
            next_t = now + step_s
            # The controller has motion capture when its commands carry fresh pose stamps (seeing poses
            # here is not enough: its own subscription may not be matched yet).
            # Stamps compared with stamps, arrival with the clock: the stamps may be the mocap PC's.
            mocap_ok = self.last_mocap_t - self.last_command_t < 0.1 and now - self.last_mocap_rx < 0.1
            for a in self.mission.step(now, self.state, self.truth, mocap_ok, *self.vehicle_ready(),
                                       q_enu_flu=self.truth_q, truth_t=self.truth_t):
                self.execute(a, now)
            if progress is not None and self.mission.phases and self.mission.phases[-1].name != phase:
                phase = self.mission.phases[-1].name
                progress(now, phase)
        # let the last service answers arrive
        end = time.monotonic() + 2.0
        while self.pending and time.monotonic() < end:
            _spin_once(self, timeout_sec=0.05)
        self.take_telemetry()




class OperatorNode(Node):
    """What the operator console and the real-flight preflight see and do (quad_bringup.teleop,
    real_flight): flight state, the bridge's vehicle_state and link diagnostics, motion capture,
    the reference; the controller's services and the bridge's ~/kill. Wall clock (a real flight)."""

    def __init__(self, rigid_body: str, controller: str = "sosm_controller", bridge: str = "quad_bridge"):
        super().__init__("quadfly_operator")
        self.view: dict = {"state": None, "failsafe": None, "vehicle": None, "pos_enu": None, "ref_enu": None,
                           "mocap_stamp_s": None, "last_transition": None, "link": {}, "controller_diag_s": None}
        self._poses: list[float] = []          # wall receipt times of the last poses (rate)
        self.create_subscription(String, "flight_state", self._on_state, LATCHED_QOS)
        self.create_subscription(String, "vehicle_state", self._on_vehicle, LATCHED_QOS)
        self.create_subscription(PoseStamped, f"/vrpn_mocap/{rigid_body}/pose", self._on_pose, MOCAP_QOS)
        self.create_subscription(PoseStamped, f"/{controller}/reference", self._on_ref, 10)
        self.create_subscription(String, f"/{controller}/transitions", self._on_transition, latched_qos(50))
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.pub_pose = self.create_publisher(PoseStamped, "command_pose", 10)
        self.clients_ = {n: self.create_client(Trigger, n) for n in ("arm", "disarm", "takeoff", "land",
                                                                        "emergency_stop")}
        self.clients_["kill"] = self.create_client(Trigger, f"/{bridge}/kill")
        self.clients_["preflight"] = self.create_client(Trigger, f"/{controller}/preflight")
        self.clients_["preflight_passed"] = self.create_client(Trigger, f"/{controller}/preflight_passed")
        self._controller, self._bridge = controller, bridge

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_state(self, m: String) -> None:
        self.view["state"] = m.data

    def _on_vehicle(self, m: String) -> None:
        try:
            self.view["vehicle"] = json.loads(m.data)
        except ValueError:
            pass

    def _on_pose(self, m: PoseStamped) -> None:
        p = m.pose.position
        self.view["pos_enu"] = (p.x, p.y, p.z)
        self.view["mocap_stamp_s"] = stamp_to_s(m.header.stamp)
        t = time.monotonic()
        self._poses.append(t)
        while self._poses and self._poses[0] < t - 2.0:
            del self._poses[0]

    def mocap_rate_hz(self) -> float:
        ts = self._poses
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 2 and ts[-1] > ts[0] else 0.0

    def _on_ref(self, m: PoseStamped) -> None:
        p = m.pose.position
        self.view["ref_enu"] = (p.x, p.y, p.z)

    def _on_transition(self, m: String) -> None:
        self.view["last_transition"] = m.data

    def _on_diag(self, m: DiagnosticArray) -> None:
        for st in m.status:
            kv = {v.key: v.value for v in st.values}
            if st.name.startswith(f"{self._bridge}:"):
                self.view["link"] = kv
            elif st.name.startswith(f"{self._controller}:"):
                self.view["failsafe"] = kv.get("failsafe")
                self.view["controller_diag_s"] = time.monotonic()

    def call(self, name: str, done=None):
        """Asynchronous: ``done(ok, message)`` when answered; a service nobody offers is never answered."""
        fut = self.clients_[name].call_async(Trigger.Request())
        if done is not None:
            fut.add_done_callback(lambda f: done(bool(f.result() and f.result().success),
                                                 f.result().message if f.result() else "no response"))
        return fut

    def hold_here(self) -> bool:
        """command_pose at the newest mocap position (the controller refuses it outside FLYING)."""
        pos = self.view["pos_enu"]
        if pos is None:
            return False
        m = PoseStamped()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = "world"
        m.pose.position.x, m.pose.position.y, m.pose.position.z = pos
        m.pose.orientation.w = 1.0
        self.pub_pose.publish(m)
        return True

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            _spin_once(self, max(0.0, min(0.02, end - time.monotonic())))
            if time.monotonic() >= end:
                return
