"""ROS 2 simulator node: impersonates vrpn_mocap and closes the loop. The only file here touching rclpy.

Topics:
  out  /vrpn_mocap/<rigid_body>/pose   geometry_msgs/PoseStamped   (SensorDataQoS: BEST_EFFORT, KEEP_LAST 5,
                                                                    frame world), as vrpn_mocap publishes it
  out  /vrpn_mocap/<rigid_body>/twist  geometry_msgs/TwistStamped  (same; angular in mocap.twist_angular_frame,
                                       world as vrpn_mocap; created at the first twist, never without
                                       mocap.stream_velocity; see mocap.py for bursts and stamps)
  out  ~/odom        nav_msgs/Odometry             ground truth (twist in the body frame, as Odometry says)
  out  ~/motors      sensor_msgs/JointState        actual per-motor thrust [N] in ``effort`` (motor1..4),
                                                 stamped with simulated time
  out  /clock        rosgraph_msgs/Clock           lockstep mode only
  out  /diagnostics  diagnostic_msgs/DiagnosticArray
  in   command_wrench  geometry_msgs/WrenchStamped  force.z = thrust [N], torque [N·m], body FLU

Modes: ``lockstep`` publishes the poses released at t, then waits (wall time, up to
``lockstep_timeout_s``) for the command stamped with the last of them, applies it and steps on:
deterministic and faster than real time; the other nodes run on /clock. While motion capture is
lost (dropouts, outage) there is no command to wait for, and the sim paces itself by pumping the
executor briefly each sample period so that the controller's watchdog commands get through.
``realtime`` steps with the wall clock (times ``realtime_factor``) and stamps with ROS time.
"""
from __future__ import annotations

import math
import os
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from quad_common import cdr
from quad_common.config import ConfigError, param_names
from quad_common.domain import NotIsolated, guard_simulation
from quad_common.executor_node import make_executor
from quad_common.stalls import StallMeter
from quad_common.ros_node import (MOCAP_QOS, NodeParams, diagnostics, quiet_publisher, quiet_subscription, run_node,
                                   set_stamp)
from quad_common.stamps import s_to_sec_ns

from .disturbances import Disturbances
from .pwm_stage import open_stage
from .simulator import SimNodeParams, Simulator

# Commands are subscribed with room for 10: lockstep matches each pose's command and must not lose one.
COMMAND_SUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
MOTOR_NAMES = ("motor1", "motor2", "motor3", "motor4")
REALTIME_PERIOD_S = 0.002     # realtime mode's tick (wall)
RUNTIME_SETTABLE = ("disturbances.", "mocap.position_noise_m", "mocap.attitude_noise_rad", "mocap.velocity_noise_mps",
                    "mocap.angular_velocity_noise_rps", "mocap.dropout_probability", "mocap.outage_",
                    "mocap.latency_s", "mocap.jitter_s", "command_timeout_s", "lockstep_timeout_s", "realtime_factor")


class SimNode(Node):
    def __init__(self):
        super().__init__("quad_sim")
        read_only = [n for n in param_names(SimNodeParams) if not n.startswith(RUNTIME_SETTABLE)]
        self.params = NodeParams(self, SimNodeParams, read_only, on_change=self._on_params)
        p = self.params.value
        # Before anything is published: never on a real flight's domain, never beyond this host.
        self._domain_lease = guard_simulation(self.context.get_domain_id(), os.environ, p.allow_network_discovery)
        self.sim = Simulator(p)
        self.lockstep = p.mode == "lockstep"
        base = f"/vrpn_mocap/{p.rigid_body}"
        self.pub_pose = self.create_publisher(PoseStamped, f"{base}/pose", MOCAP_QOS)
        self.pub_twist = None          # created at the first twist, as vrpn_mocap does
        # Ground truth, clock and diagnostics: no QoS-event handlers in every wait set (quiet_publisher).
        self.pub_odom = self.create_publisher(Odometry, "~/odom", 10, event_callbacks=quiet_publisher())
        self.pub_motors = self.create_publisher(JointState, "~/motors", 10, event_callbacks=quiet_publisher())
        self.pub_clock = (self.create_publisher(Clock, "/clock", 10, event_callbacks=quiet_publisher())
                          if self.lockstep else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10, event_callbacks=quiet_publisher())
        # The loop's messages and the ground truth as CDR bytes (quad_common.cdr: rclpy's conversion was most
        # of their cost)
        self.create_subscription(WrenchStamped, "command_wrench", self._on_command, COMMAND_SUB_QOS, raw=True)
        self._world_header = cdr.header_prefix(0, 0, p.world_frame_id)
        self._odom_header = cdr.odometry_prefix(0, 0, p.world_frame_id, f"{p.rigid_body}/base_link")
        self.malformed_commands = 0
        self._waiting_for: tuple[int, int] | None = None
        # lockstep: the recorder's progress (its ~/progress, s on the simulated clock); None: no recorder heard
        self._recorder_t: float | None = None
        self._recorder_lost = False
        self.recorder_waits = self.recorder_timeouts = 0
        if self.lockstep and p.lockstep_recorder_max_lag_s > 0.0:
            self.create_subscription(Clock, p.lockstep_recorder_topic, self._on_recorder_progress, 10,
                                     event_callbacks=quiet_subscription())
        self._matched = False
        self.lockstep_timeouts = 0
        self.commands = 0
        self._next_odom = 0.0
        self._wall0 = time.monotonic()
        self._stage_frames = 0
        self.create_timer(1.0, self._publish_diagnostics)
        self.stage = None
        if p.actuator_input == "mavlink":
            self.stage = open_stage(p.stage, p.stage_board, p.stage_link)   # the firmware, on a fake board
            self.pub_stage = self.create_publisher(Float64MultiArray, "~/stage_pulses", 10)
        # Lockstep: simulated time is ROS time (published on /clock). Realtime: simulated t = 0 is ROS time
        # now, taken together with the wall clock that paces the simulation (stamps = capture times).
        self._wall0 = time.monotonic()
        self._epoch = 0.0 if self.lockstep else self.get_clock().now().nanoseconds * 1e-9
        self.loop_health = None
        self._stage_last_frame_s = math.nan      # ROS time [s] of the stage's newest pulse frame
        if not self.lockstep:
            self.loop_health = StallMeter(REALTIME_PERIOD_S)     # how late the real-time step ran, and why
            self.create_timer(REALTIME_PERIOD_S, self._realtime_step)
        self.get_logger().info(f"up: {p.mode}, publishing {base}/pose at {p.mocap.rate_hz} Hz, "
                               f"plant step {p.plant_dt_s * 1e3:.1f} ms, motors {p.motors.model}")

    def _on_params(self, p: SimNodeParams) -> None:
        self.sim.params = p
        self.sim.disturbances = Disturbances(p.disturbances)
        self.sim.mocap.params = p.mocap
        self.get_logger().info("parameters updated")

    def _on_command(self, buf: bytes) -> None:
        """command_wrench as CDR bytes (quad_common.cdr)."""
        if self.stage is not None:
            return          # the motors listen to the onboard stage, not to the controller
        try:
            sec, ns, _frame, force, torque = cdr.decode_wrench_stamped(buf)
        except cdr.CdrError as e:
            self.malformed_commands += 1
            self.get_logger().warning(f"malformed command ignored: {e}", throttle_duration_sec=1.0)
            return
        if not all(math.isfinite(v) for v in (force[2], *torque)):
            self.get_logger().warning("non-finite command ignored")
            return
        self.sim.set_wrench(force[2], torque)
        self.commands += 1
        if self._waiting_for == (sec, ns):
            self._matched = True

    def publish_samples(self, samples) -> None:
        p = self.params.value
        for s in samples:
            stamp = s_to_sec_ns(self._epoch + s.pose_stamp_s)
            x, y, z = s.pos_w
            qw, qx, qy, qz = s.q_wb
            self.pub_pose.publish(cdr.encode_stamped_prefixed(cdr.with_stamp(self._world_header, *stamp),
                                                              (x, y, z, qx, qy, qz, qw)))
            if p.mocap.stream_velocity:
                if self.pub_twist is None:
                    self.pub_twist = self.create_publisher(TwistStamped, f"/vrpn_mocap/{p.rigid_body}/twist",
                                                           MOCAP_QOS)
                self.pub_twist.publish(cdr.encode_stamped_prefixed(
                    cdr.with_stamp(self._world_header, *s_to_sec_ns(self._epoch + s.twist_stamp_s)),
                    (*s.vel_w, *s.omega)))
            self._waiting_for = stamp
            self._matched = False

    def _on_recorder_progress(self, msg: Clock) -> None:
        self._recorder_t = msg.clock.sec + msg.clock.nanosec * 1e-9 - self._epoch
        self._recorder_lost = False

    def _wait_for_recorder(self, executor) -> None:
        """Lockstep: hold the simulated time while the recorder is more than lockstep_recorder_max_lag_s
        behind it. Bounded: a recorder not caught up within lockstep_recorder_timeout_s is taken as gone
        (killed, or not recording /clock) and the flight goes on without it until it reports again."""
        p = self.params.value
        if p.lockstep_recorder_max_lag_s <= 0.0 or self._recorder_t is None or self._recorder_lost:
            return
        def caught_up() -> bool:
            return self.sim.t_s - self._recorder_t <= p.lockstep_recorder_max_lag_s
        if caught_up():
            return
        self.recorder_waits += 1
        if _timed_out(executor, caught_up, p.lockstep_recorder_timeout_s):
            self.recorder_timeouts += 1
            self._recorder_lost = True
            self.get_logger().warning(f"lockstep: the recorder is {self.sim.t_s - self._recorder_t:.2f} s behind "
                                      f"and not caught up within {p.lockstep_recorder_timeout_s} s: no longer waiting for it")

    def publish_clock(self) -> None:
        self.pub_clock.publish(cdr.encode_clock(*s_to_sec_ns(self._epoch + self.sim.t_s)))

    def publish_truth(self) -> None:
        p = self.params.value
        t = self.sim.t_s
        if t + 1e-9 < self._next_odom:
            return
        self._next_odom = t + 1.0 / p.odom_rate_hz
        s = self.sim.state
        stamp = s_to_sec_ns(self._epoch + t)
        # Odometry's twist is in child_frame_id: the world velocity rotated into the body (R^T v).
        w, x, y, z = s.q_wb
        vx, vy, vz = s.vel_w
        r = ((1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)),
             (2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)),
             (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)))   # R^T
        v_b = (r[0][0] * vx + r[0][1] * vy + r[0][2] * vz, r[1][0] * vx + r[1][1] * vy + r[1][2] * vz,
               r[2][0] * vx + r[2][1] * vy + r[2][2] * vz)
        self.pub_odom.publish(cdr.encode_odometry(cdr.with_stamp(self._odom_header, *stamp), s.pos_w,
                                                  (x, y, z, w), v_b, s.omega_b))
        self.pub_motors.publish(cdr.encode_joint_state(*stamp, "", MOTOR_NAMES, (), (),
                                                       [float(f) for f in self.sim.motors.thrust_n]))

    # --- lockstep ---------------------------------------------------------------------------
    def spin_lockstep(self, executor) -> None:
        last_note = 0.0
        while rclpy.ok() and self.count_publishers("command_wrench") == 0:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - last_note > 5.0:
                self.get_logger().info("lockstep: waiting for a publisher on command_wrench")
                last_note = time.monotonic()
        period = 1.0 / self.params.value.mocap.rate_hz
        while rclpy.ok():
            self._wait_for_recorder(executor)
            samples = self.sim.advance_to_next_event(self.sim.t_s + period)
            # a capture that waits for the driver's next poll (a 75 Hz server, a 100 Hz poll: one poll in
            # four has no release): step on, without a /clock either (the next step's carries the time on,
            # 10 ms later): a /clock wakes every node on simulated time, and this one has nothing for them
            # to act on. Sleeping here cost a third of the lockstep's wall time.
            polled_soon = not samples and self.sim.mocap.next_release_s < self.sim.t_s + period
            if not polled_soon:
                self.publish_clock()
            if samples:
                self.publish_samples(samples)
            self.publish_truth()         # after the samples: the controller computes meanwhile
            if samples:
                if _timed_out(executor, lambda: self._matched, self.params.value.lockstep_timeout_s):
                    self.lockstep_timeouts += 1
            elif not polled_soon:
                executor.spin_once(timeout_sec=0.002)   # nothing captured (outage, dropouts): let the rest run
            executor.spin_once(timeout_sec=0.0)

    # --- realtime ---------------------------------------------------------------------------
    def _realtime_step(self) -> None:
        self.loop_health.tick()
        target = (time.monotonic() - self._wall0) * self.params.value.realtime_factor
        if self.stage is None:
            samples = self.sim.advance_to(target)
            self.publish_truth()
        else:
            # The onboard stage runs its own loop beside the vehicle: after a late tick (a stall of this
            # process) it is stepped through the interval at its firmware's loop period (at least a plant
            # step), not once, so that its link failsafe (hold, ramp, minimum pulses) runs on the vehicle's
            # time, not the stall's. Once a tick at least: it reads the link even when no step is due.
            dt = self.params.value.plant_dt_s
            step = max(self.stage.cfg["loop_period_s"], dt)
            samples = self._stage_step_to(min(target, self.sim.t_s + step))
            while self.sim.t_s + dt <= target + 1e-9:
                samples += self._stage_step_to(min(target, self.sim.t_s + step))
        self.publish_samples(samples)

    def _stage_step_to(self, t_s: float) -> list:
        """One stage loop at the present simulated time, then the plant on to ``t_s`` under its pulses,
        and the ground truth when due (a late tick's interval is then sampled too, not only its end)."""
        esc = self.params.value.esc
        pulses = self.stage.step(self.sim.t_s)
        self.sim.set_motor_commands([esc.thrust(i, u) for i, u in enumerate(pulses)])
        if self.stage.counters["pulse_frames"] != self._stage_frames:
            self._stage_frames = self.stage.counters["pulse_frames"]
            self._stage_last_frame_s = self._epoch + self.sim.t_s
            self.pub_stage.publish(Float64MultiArray(data=pulses))
        samples = self.sim.advance_to(t_s)
        self.publish_truth()
        return samples

    def _publish_diagnostics(self) -> None:
        s = self.sim
        wall = time.monotonic() - self._wall0
        kv = {"sim_time_s": f"{s.t_s:.3f}", "sim_s_per_wall_s": f"{s.t_s / max(wall, 1e-9):.2f}",
              "commands": str(self.commands), "malformed_commands": str(self.malformed_commands),
              "stale_command_steps": str(s.stale_command_steps),
              "mocap_captured": str(s.mocap.captured), "mocap_dropped": str(s.mocap.dropped),
              "lockstep_timeouts": str(self.lockstep_timeouts), "on_ground": str(s.plant.on_ground),
              "lockstep_recorder_waits": str(self.recorder_waits),
              "lockstep_recorder_timeouts": str(self.recorder_timeouts)}
        if self.loop_health is not None:
            kv.update(self.loop_health.as_diagnostics())
        if self.stage is not None:
            g, c = self.stage, self.stage.counters
            kv.update({"stage_state": g.state, "stage_armed": str(g.armed), "stage_pulses_us": str(g.pulses_us),
                       "stage_last_frame_s": f"{self._stage_last_frame_s:.6f}",
                       "stage_frames_received": str(c["frames"]), "stage_lost": str(c["lost"]),
                       "stage_failsafe_disarms": str(c["failsafe_disarms"]),
                       "stage_rearm_acknowledged": str(c["rearm_acknowledged"]), "stage_resets": str(g.resets)})
            for r, n in g.rejected.items():
                kv[f"stage_rejected_{r}"] = str(n)
        stamp = DiagnosticArray().header.stamp
        set_stamp(stamp, self._epoch + s.t_s)
        self.pub_diag.publish(diagnostics(f"{self.get_name()}: simulator", self.params.value.rigid_body,
                                          DiagnosticStatus.OK, f"{self.params.value.mode}, t = {s.t_s:.2f} s", kv, stamp))


def _timed_out(executor, done, timeout_s: float) -> bool:
    """Spin ``executor`` until ``done()`` or shutdown; True if ``timeout_s`` of wall time passed first."""
    deadline = time.monotonic() + timeout_s
    while not done() and rclpy.ok():
        left = deadline - time.monotonic()
        if left <= 0.0:
            return True
        executor.spin_once(timeout_sec=left)
    return False


def _spin(node: SimNode) -> None:
    executor = make_executor()
    executor.add_node(node)
    try:
        if node.lockstep:
            node.spin_lockstep(executor)
        else:
            executor.spin()
    finally:
        # Release the node's handles before destroy_node(): a node still held by an executor's wait
        # set makes destroy_node() spin forever at 100 % CPU (seen once after SIGTERM in realtime mode).
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def main(args=None) -> int:
    return run_node(SimNode, "quad_sim", args, spin=_spin, params_cls=SimNodeParams,
                    config_errors=(ConfigError, NotIsolated))


if __name__ == "__main__":
    sys.exit(main())
