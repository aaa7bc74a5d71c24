"""ROS 2 controller node: motion capture in, body wrench out. The only file here touching rclpy.

Topics (REP 103: world ENU, body FLU, SI):
  in   /vrpn_mocap/<rigid_body>/pose   geometry_msgs/PoseStamped   (BEST_EFFORT, KEEP_LAST 5, frame world:
                                                                    vrpn_mocap's SensorDataQoS)
  in   /vrpn_mocap/<rigid_body>/twist  geometry_msgs/TwistStamped  (same; not subscribed with pose_difference)
  in   command_pose         geometry_msgs/PoseStamped             position setpoint (REP 147)
  in   command_trajectory   trajectory_msgs/MultiDOFJointTrajectory timed points (REP 147)
  in   vehicle_state        std_msgs/String (latched)  the bridge's view of the vehicle (JSON,
                            safety.VehicleState): arming/take-off interlocks, the kill, the stage's state
  out  command_wrench       geometry_msgs/WrenchStamped  force.z = thrust [N], torque [N·m], body FLU,
                                                         stamp = stamp of the pose it was computed from
  out  flight_state         std_msgs/String (latched)     DISARMED, ARMED, TAKING_OFF, FLYING, ...
  out  ~/transitions        std_msgs/String  every supervisor transition:
                            "t=<s> <STATE>/<FAILSAFE> -> <STATE>/<FAILSAFE>: <reason>"
  out  ~/requests           std_msgs/String (latched, depth 100)  every request applied, as JSON
                            (request_log.py): what a bag needs to replay the flight through the core
  out  ~/input_log          std_msgs/String (latched, depth 100)  the order and receive times of the poses,
                            twists and watchdog ticks handled, in batches (input_log.py): the replay is exact
  out  ~/s_q ~/sigma ~/tau_a ~/tau_p   geometry_msgs/Vector3Stamped  (paper body frame A = FRD)
  out  ~/attitude_error     geometry_msgs/QuaternionStamped  q_e = (q0e, q_e) (paper frames)
  out  ~/reference          geometry_msgs/PoseStamped        active position reference (ENU)
  out  /diagnostics         diagnostic_msgs/DiagnosticArray
Services (std_srvs/Trigger): arm, disarm, takeoff, land, emergency_stop, ~/start_trajectory,
  ~/preflight (no action: success when every arming interlock passes; message = the rows as JSON,
  [{"name", "ok", "detail"}, ...], arming and then take-off checks, then the "preflight" row),
  ~/preflight_passed (the bringup's report passed: taken only while every arming interlock passes;
  with safety.require_preflight arming is refused until then).
"""
from __future__ import annotations

import json
import math
import os
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_common import cdr
from quad_common.hot_path_node import HotPath
from quad_common.ros_node import (COMMAND_PUB_QOS, LATCHED_QOS, MOCAP_QOS, NodeParams, diagnostics, latched_qos,
                                   quiet_publisher, quiet_subscription, run_node)
from quad_common.stalls import StallMeter
from quad_common.stamps import s_to_sec_ns, sec_ns_to_s

from . import input_log
from .flight_core import Command, ControllerParams, FlightCore
from .mocap_input import PoseIn, TwistIn, sim_receive_ns
from .request_log import Request
from .safety import ARM_CHECKS, VehicleState

# GIL hand-off (sys.setswitchinterval): with the hot-path thread on, how long it may wait for the GIL
# while the main thread runs Python. Left at CPython's 5 ms: 0.5 ms was measured and bought nothing on
# the shared 2-core host (4 interleaved runs, load 15-29: p50 9.0 ms with 0.5 ms, 6.0 ms with 5 ms;
# docs/benchmarks.md, "Where the node path's time goes"). QUAD_SOSM_SWITCH_INTERVAL_S [s] sets it, for
# that measurement only.

READ_ONLY = ("rigid_body", "watchdog_period_s", "diagnostics_period_s", "publish_internal_signals",
             "input.world_frame_id", "input.velocity_source",
             "safety.require_vehicle_link", "safety.require_preflight")     # a running real flight's interlock is not switched off


class ControllerNode(Node):
    def __init__(self):
        super().__init__("sosm_controller")
        # One lock for the core and this node's state: the hot-path thread (pose, twist -> command) and the
        # main executor's callbacks (watchdog, services, setpoints, vehicle_state, parameters, diagnostics).
        # Reentrant: a parameter change arrives inside rclpy's parameter service, itself under the lock.
        self._lock = threading.RLock()
        self.params = NodeParams(self, ControllerParams, READ_ONLY, on_change=self._locked(self._on_params))
        p = self.params.value
        self.core = FlightCore(p)
        self._n_transitions = 0
        self._latencies: list[float] = []
        self._proc_us: list[float] = []
        self._poses_window = 0
        self._window_t0 = time.monotonic()
        self._stamps: dict[float, tuple[int, int]] = {}    # float stamp -> the exact (sec, nanosec) it came from
        self.input_log = input_log.InputLog()
        base = f"/vrpn_mocap/{p.rigid_body}"
        # Receive clock (mocap age, failsafe): monotonic. With use_sim_time the ROS clock is the simulated
        # time (monotonic in lockstep); otherwise the steady clock, which NTP cannot step.
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        # The mocap inputs on their own thread and wait set (quad_common.hot_path_node): the main executor never
        # waits on them, so a pose does not pay its wait-set rebuild (~130 us) before the command goes out.
        # Pose first, then twist, at each wake-up: the twist of the pose's sample, arriving ~50 us behind it
        # while the pose is handled, is taken in the same wake-up (the command waits for the pair).
        # Off by default (the executor serves them, the same pass: HotPath's threaded=False). Threaded, the
        # pose -> command p50 fell 1.38 -> 1.09 ms on a quiet host, but in HIL flights 2-18 % of the poses
        # (32 % in a failed flight beside a second suite) came in batches and were superseded, against 0.04-0.1 %
        # through the executor, and beside a second suite HIL flights failed on 0.1 s mocap gaps that no node's loop
        # health showed (docs/benchmarks.md, "The mocap hot path"). In lockstep it cost ~6 ms a pose.
        # QUAD_SOSM_MOCAP_THREAD=1 turns it on in real time, for measuring (quadfly bench ros --probe).
        threaded = os.environ.get("QUAD_SOSM_MOCAP_THREAD", "0") == "1" and not self._sim_time
        self.hot = HotPath(self, self._lock, "mocap_hot_path", threaded=threaded)
        # Taken and published as CDR bytes (quad_common.cdr): rclpy's message conversion was most of a cold
        # wake-up's cost on the loop's path (docs/benchmarks.md, "Where the node path's time goes").
        self._sub_pose = self.hot.subscribe(PoseStamped, f"{base}/pose", MOCAP_QOS, self._poses, raw=True)
        self._sub_twist = None
        if p.input.velocity_source in ("twist", "auto"):
            self._sub_twist = self.hot.subscribe(TwistStamped, f"{base}/twist", MOCAP_QOS, self._twists, raw=True)
        self.malformed = {"pose": 0, "twist": 0}      # buffers that were not the message (cdr.CdrError)
        self._cmd_header = cdr.header_prefix(0, 0, f"{p.rigid_body}/base_link")
        self._frd_header = cdr.header_prefix(0, 0, "body_frd")
        self._world_header = cdr.header_prefix(0, 0, p.input.world_frame_id)
        for t, name, cb, qos in ((PoseStamped, "command_pose", self._on_command_pose, 10),
                                 (MultiDOFJointTrajectory, "command_trajectory", self._on_command_trajectory, 10),
                                 (String, "vehicle_state", self._on_vehicle_state, LATCHED_QOS)):
            self.create_subscription(t, name, self._locked(cb), qos, event_callbacks=quiet_subscription())
        self._rejected_vehicle_states = 0
        self.pub_cmd = self.create_publisher(WrenchStamped, "command_wrench", COMMAND_PUB_QOS)
        # Off the loop's path: no QoS-event handlers to add to every wait set (quiet_publisher); the
        # mocap subscriptions and the command keep rclpy's incompatible-QoS warnings.
        def pub(t, name, qos):
            return self.create_publisher(t, name, qos, event_callbacks=quiet_publisher())
        self.pub_state = pub(String, "flight_state", LATCHED_QOS)
        self.pub_diag = pub(DiagnosticArray, "/diagnostics", 10)
        self.pub_transitions = pub(String, "~/transitions", latched_qos(50))
        self.pub_requests = pub(String, "~/requests", latched_qos(100))
        self.pub_input_log = pub(String, "~/input_log", latched_qos(100))
        if p.publish_internal_signals:
            self.pub_sq = pub(Vector3Stamped, "~/s_q", 10)
            self.pub_sigma = pub(Vector3Stamped, "~/sigma", 10)
            self.pub_tau_a = pub(Vector3Stamped, "~/tau_a", 10)
            self.pub_tau_p = pub(Vector3Stamped, "~/tau_p", 10)
            self.pub_qe = pub(QuaternionStamped, "~/attitude_error", 10)
            self.pub_ref = pub(PoseStamped, "~/reference", 10)
        for name, fn in (("arm", self.core.arm), ("disarm", self.core.disarm), ("takeoff", self.core.takeoff),
                         ("land", self.core.land), ("start_trajectory", self.core.start_builtin),
                         ("preflight_passed", self.core.acknowledge_preflight)):
            self.create_service(Trigger, f"~/{name}" if name in ("start_trajectory", "preflight_passed") else name,
                                self._locked(self._trigger(name, fn)))
        self.create_service(Trigger, "emergency_stop", self._locked(self._on_estop))
        self.create_service(Trigger, "~/preflight", self._locked(self._on_preflight))
        self.loop_health = StallMeter(p.watchdog_period_s)        # how late the watchdog ran, and why
        self.create_timer(p.watchdog_period_s, self._locked(self._on_watchdog))
        self.create_timer(p.diagnostics_period_s, self._locked(self._publish_diagnostics))
        self._publish_state()
        self.hot.start()
        self.get_logger().info(f"up: {base}/pose -> command_wrench, state {self.core.state.value}, "
                               f"K_d {p.gains.kd_diag}, alpha {p.gains.alpha}")

    def destroy_node(self) -> None:
        self.hot.stop()      # the thread ends before the subscriptions it holds go (no hang: it is woken)
        super().destroy_node()

    # --- helpers ----------------------------------------------------------------------------
    def _locked(self, fn):
        """``fn`` run under the node's lock (the main executor's side of the hot path)."""
        lock = self._lock

        def run(*a):
            with lock:
                return fn(*a)
        return run

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _now(self) -> float:
        return self._now_ns() * 1e-9

    def _rx_ns(self) -> int:
        return self._now_ns() if self._sim_time else time.monotonic_ns()

    def _received(self, info, stamp_s: float) -> tuple[int, int]:
        """(rx_ns, now_ns) of a sample stamped ``stamp_s``: when DDS received it, on the receive clock and
        on the ROS clock (the rmw's received_timestamp, system clock, less the time it then waited in this
        node's queue). In simulated time the clock stands still while a lockstep sim waits: now, or the
        stamp when the step's /clock is still on its way (mocap_input.sim_receive_ns)."""
        now = self._now_ns()
        if self._sim_time:
            local_ns = round(self.core.input.stamps.local_s(stamp_s) * 1e9)
            cap_ns = round(self.core.params.supervisor.level_after_s * 1e9)
            return sim_receive_ns(now, local_ns, cap_ns), now
        recv = info.get("received_timestamp") if info else None
        waited = max(0, time.time_ns() - recv) if recv else 0
        return time.monotonic_ns() - waited, now - waited

    def _rx(self) -> float:
        return self._rx_ns() * 1e-9

    def _log_input(self, kind: str, stamp_ns: int, rx_ns: int, now_ns: int, superseded: bool = False) -> None:
        if self.input_log.add(kind, stamp_ns, rx_ns, now_ns, int(superseded)):
            self.pub_input_log.publish(String(data=self.input_log.take()))

    def _remember(self, t_s: float, stamp: tuple[int, int]) -> None:
        self._stamps[t_s] = stamp
        if len(self._stamps) > 16:
            del self._stamps[next(iter(self._stamps))]

    def _log_request(self, now_s: float, name: str, ok: bool, message: str, msg_stamp=None,
                     rx_ns: int | None = None) -> None:
        last = self.core.input.last
        self.pub_requests.publish(String(data=Request(
            now_s, None if last is None else last.stamp_s, name, ok, message,
            None if msg_stamp is None else msg_stamp.sec * 1_000_000_000 + msg_stamp.nanosec,
            self.input_log.count, rx_ns).to_json()))

    def _on_params(self, p: ControllerParams) -> None:
        self.core.set_params(p)          # atomic between two steps: under the node's lock (_locked)
        self.get_logger().info("parameters updated")

    def _after(self) -> None:
        """Log new supervisor transitions and republish the flight state."""
        tr = self.core.supervisor.transitions
        if len(tr) != self._n_transitions:
            for t in tr[self._n_transitions:]:
                text = f"{t.old} -> {t.new}: {t.reason}"
                # rclpy fixes the severity of each call site: one call per severity.
                if "failsafe" in t.reason or "EMERGENCY" in t.new:
                    self.get_logger().warning(text)
                else:
                    self.get_logger().info(text)
                self.pub_transitions.publish(String(data=f"t={t.t_s:.6f} {t.old} -> {t.new}: {t.reason}"))
            self._n_transitions = len(tr)
            self._publish_state()

    def _publish_state(self) -> None:
        self.pub_state.publish(String(data=self.core.state.value))

    def _publish(self, cmd: Command | None, t_in: float | None = None) -> None:
        self._send(cmd, t_in)
        self._finish(cmd)

    def _send(self, cmd: Command | None, t_in: float | None = None) -> None:
        """The command on the wire: the first thing done once the core has computed it."""
        if cmd is not None:
            # the pose's stamp, bit for bit (lockstep matches on it)
            sec, ns = self._stamps.get(cmd.stamp_s) or s_to_sec_ns(cmd.stamp_s)
            tx, ty, tz = cmd.torque_flu
            self.pub_cmd.publish(cdr.encode_stamped_prefixed(cdr.with_stamp(self._cmd_header, sec, ns),
                                                             (0.0, 0.0, cmd.thrust_n, tx, ty, tz)))
            if t_in is not None:
                self._proc_us.append((time.perf_counter() - t_in) * 1e6)
                self._latencies.append(self._now() - self.core.input.stamps.local_s(cmd.stamp_s))   # stamp on this clock

    def _finish(self, cmd: Command | None) -> None:
        """What follows a command, after it went out: internal signals, transitions, flight state."""
        if cmd is not None and cmd.output is not None and self.params.value.publish_internal_signals:
            self._publish_signals(cmd)
        self._after()

    def _publish_signals(self, cmd: Command) -> None:
        o = cmd.output
        sec, ns = s_to_sec_ns(cmd.stamp_s)
        frd = cdr.with_stamp(self._frd_header, sec, ns)
        for pub, v in ((self.pub_sq, o.s_q), (self.pub_sigma, o.sigma), (self.pub_tau_a, o.tau_a),
                       (self.pub_tau_p, o.tau_p)):
            pub.publish(cdr.encode_stamped_prefixed(frd, v))
        qx, qy, qz = o.q_e
        self.pub_qe.publish(cdr.encode_stamped_prefixed(frd, (qx, qy, qz, o.q0e)))
        if cmd.ref_pos_enu is not None:
            x, y, z = cmd.ref_pos_enu
            self.pub_ref.publish(cdr.encode_stamped_prefixed(cdr.with_stamp(self._world_header, sec, ns),
                                                             (x, y, z, 0.0, 0.0, 0.0, 1.0)))

    # --- callbacks --------------------------------------------------------------------------
    def _malformed(self, kind: str, err: cdr.CdrError) -> None:
        """A buffer on a mocap topic that is not its message: counted, never handed on."""
        self.malformed[kind] += 1
        self.get_logger().warning(f"malformed {kind} rejected ({self.malformed[kind]} so far): {err}",
                                  throttle_duration_sec=1.0)

    def _poses(self, batch: list) -> None:
        """A batch of PoseStamped as CDR bytes (quad_common.cdr), oldest first."""
        for k, (buf, inf) in enumerate(batch):
            t_in = time.perf_counter()
            try:
                sec, ns, frame_id, pos, (qx, qy, qz, qw) = cdr.decode_pose_stamped(buf)
            except cdr.CdrError as e:
                self._malformed("pose", e)
                continue
            self._poses_window += 1
            stamp_s = sec_ns_to_s(sec, ns)
            self._remember(stamp_s, (sec, ns))
            rx, now = self._received(inf, stamp_s)
            old = k < len(batch) - 1
            cmd = self.core.on_pose(PoseIn(stamp_s, frame_id, pos, (qw, qx, qy, qz)), rx * 1e-9, now * 1e-9, old)
            self._send(cmd, t_in)
            self._log_input(input_log.POSE, sec * 1_000_000_000 + ns, rx, now, old)
            self._finish(cmd)

    def _twists(self, batch: list) -> None:
        """A batch of TwistStamped as CDR bytes, oldest first."""
        for k, (buf, inf) in enumerate(batch):
            t_in = time.perf_counter()
            try:
                sec, ns, frame_id, vel, omega = cdr.decode_twist_stamped(buf)
            except cdr.CdrError as e:
                self._malformed("twist", e)
                continue
            stamp_s = sec_ns_to_s(sec, ns)
            self._remember(stamp_s, (sec, ns))
            rx, now = self._received(inf, stamp_s)
            old = k < len(batch) - 1
            cmd = self.core.on_twist(TwistIn(stamp_s, frame_id, vel, omega), rx * 1e-9, now * 1e-9, old)
            self._send(cmd, t_in)
            self._log_input(input_log.TWIST, sec * 1_000_000_000 + ns, rx, now, old)
            self._finish(cmd)

    def _on_watchdog(self) -> None:
        self.loop_health.tick()
        if self.hot.error is not None:      # the mocap path is dead: end the node loudly (not a silent failsafe)
            raise RuntimeError(f"mocap hot path failed: {self.hot.error!r}")
        rx, now = self._rx_ns(), self._now_ns()
        sup = self.core.supervisor
        n = len(sup.transitions)
        cmd = self.core.tick(rx * 1e-9, now * 1e-9)
        if cmd is not None or len(sup.transitions) != n:     # a tick that changed nothing need not be replayed
            self._log_input(input_log.TICK, 0, rx, now)
        if self.input_log.due(rx):
            self.pub_input_log.publish(String(data=self.input_log.take()))
        self._publish(cmd)

    def _trigger(self, name, fn):
        with_rx = name in ("arm", "takeoff", "preflight_passed")     # the requests that judge the mocap age

        def cb(request, response):
            now, rx = self._now(), self._rx_ns()
            response.success, response.message = fn(now, rx * 1e-9) if with_rx else fn(now)
            self._log_request(now, name, response.success, response.message, rx_ns=rx)
            if response.success:
                self.get_logger().info(f"{name}: accepted: {response.message}")
            else:
                self.get_logger().warning(f"{name}: refused: {response.message}")
            self._after()
            return response
        return cb

    def _on_estop(self, request, response):
        now, rx = self._now(), self._rx_ns()
        (response.success, response.message), cmd = self.core.emergency_stop(now, rx * 1e-9)
        self._log_request(now, "emergency_stop", response.success, response.message, rx_ns=rx)
        self._publish(cmd)      # motors off now, not at the next pose
        self.get_logger().error("emergency_stop: motors off")
        return response

    def _on_vehicle_state(self, msg: String) -> None:
        try:
            vs = VehicleState.from_json(msg.data)
        except ValueError as e:
            self._rejected_vehicle_states += 1
            self.get_logger().warning(f"vehicle_state rejected: {e}")
            return
        self._publish(self.core.on_vehicle_state(vs, self._now(), self._rx()))

    def _on_preflight(self, request, response):
        rows = self.core.preflight(self._now(), takeoff=True, rx_s=self._rx())
        response.success = all(c.ok for c in rows if c.name in ARM_CHECKS)     # arming would be accepted
        response.message = json.dumps([{"name": c.name, "ok": c.ok, "detail": c.detail} for c in rows])
        return response

    def _on_command_pose(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        now = self._now()
        ok, why = self.core.command_pose(msg.header.frame_id, (p.x, p.y, p.z), now)
        self._log_request(now, "command_pose", ok, why, msg.header.stamp)
        if not ok:
            self.get_logger().warning(f"command_pose refused: {why}")

    def _on_command_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        now = self._now()
        ok, why = self.core.command_trajectory(msg, now)
        self._log_request(now, "command_trajectory", ok, why, msg.header.stamp)
        if not ok:
            self.get_logger().warning(f"command_trajectory refused: {why}")

    def _publish_diagnostics(self) -> None:
        c = self.core
        now_w = time.monotonic()
        rate = self._poses_window / max(1e-9, now_w - self._window_t0)
        self._poses_window, self._window_t0 = 0, now_w
        lat = sorted(self._latencies)
        proc = sorted(self._proc_us)
        self._latencies, self._proc_us = [], []

        def pct(a, q):
            return a[min(len(a) - 1, int(q * len(a)))] if a else math.nan
        age = c.mocap_age_s(self._rx())
        level = DiagnosticStatus.OK
        msg = f"{c.state.value}, failsafe {c.supervisor.failsafe.value}"
        if c.supervisor.failsafe.value != "NONE" or c.state.value == "EMERGENCY":
            level = DiagnosticStatus.ERROR
        elif c.input.counters.rejected_total or any(self.malformed.values()):
            level = DiagnosticStatus.WARN
            msg += f", {c.input.counters.rejected_total + sum(self.malformed.values())} inputs rejected"
        kv = {"state": c.state.value, "failsafe": c.supervisor.failsafe.value, "reference": c.reference_name,
              "pose_rate_hz_wall": f"{rate:.1f}", "mocap_age_s": f"{age:.3f}",
              "latency_pose_to_command_p50_s": f"{pct(lat, 0.5):.4f}",
              "latency_pose_to_command_max_s": f"{(lat[-1] if lat else math.nan):.4f}",
              "processing_p50_us": f"{pct(proc, 0.5):.0f}", "processing_p99_us": f"{pct(proc, 0.99):.0f}",
              "poses": str(c.input.counters.poses), "accepted": str(c.input.counters.accepted),
              "commands": str(c.commands), "saturated": str(c.saturated),
              "refused_setpoints": str(c.refused_setpoints), "non_finite_outputs": str(c.non_finite_outputs),
              "rejected_vehicle_state": str(self._rejected_vehicle_states),
              "malformed_poses": str(self.malformed["pose"]), "malformed_twists": str(self.malformed["twist"]),
              **self.loop_health.as_diagnostics()}
        if c.compensated is not None:
            pr = c.compensated.predictor
            kv.update(predictor_link_latency_s=f"{pr.link_latency_s:.4f}",
                      predictor_link_latency_source="configured" if pr.measured_link_latency_s is None else "measured",
                      refused_link_latencies=str(c.refused_link_latencies))
        v = c.vehicle
        if v is not None:
            kv.update(vehicle_state_age_s=f"{self._now() - v.stamp_s:.3f}", stage_armed=str(v.stage_armed),
                      stage_state=str(v.stage_state), vehicle_killed=str(v.killed), battery_v=str(v.battery_v))
        ic = c.input.counters
        kv.update({"velocity_source": c.input.source, "twists": str(ic.twists), "paired_twists": str(ic.paired_twists),
                   "waiting_poses_twists": "%d/%d" % c.input.waiting, "reanchored": str(ic.reanchored),
                   "stamp_offset_s": f"{c.input.offset_s:.6f}",
                   "last_stamp_minus_clock_s": "nan" if c.input.last_offset_s is None else f"{c.input.last_offset_s:.6f}"})
        for r, n in ic.rejected.items():
            kv[f"rejected_{r}"] = str(n)
        for r, n in ic.twist_rejected.items():
            kv[f"twist_rejected_{r}"] = str(n)
        if c.supervisor.transitions:
            t = c.supervisor.transitions[-1]
            kv["last_transition"] = f"{t.old} -> {t.new}: {t.reason}"
        self.pub_diag.publish(diagnostics(f"{self.get_name()}: flight", self.params.value.rigid_body, level, msg, kv,
                                          self.get_clock().now().to_msg()))


def main(args=None) -> int:
    if "QUAD_SOSM_SWITCH_INTERVAL_S" in os.environ:     # for measuring only (above)
        sys.setswitchinterval(float(os.environ["QUAD_SOSM_SWITCH_INTERVAL_S"]))
    return run_node(ControllerNode, "sosm_controller", args, params_cls=ControllerParams)


if __name__ == "__main__":
    sys.exit(main())
