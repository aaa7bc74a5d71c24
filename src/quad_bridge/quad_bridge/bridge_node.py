"""ROS 2 bridge node: command_wrench + flight_state in, signed MAVLink toward the vehicle out.
The only file of quad_bridge that touches rclpy.

  in   command_wrench   geometry_msgs/WrenchStamped (body FLU; stamp = pose stamp: its age decides, judged
                        as bridge.py says: offset from the local clock, order, age)
  in   flight_state     std_msgs/String (latched): DISARMED/EMERGENCY -> minimum pulses at once
  out  ~/pulses         std_msgs/Float64MultiArray   the four pulse widths sent [µs]
  out  vehicle_state    std_msgs/String (RELIABLE + TRANSIENT_LOCAL, depth 1): one JSON object, at
                        vehicle_state_period_s and on every change: stamp_s, heartbeat_age_s, stage_armed,
                        stage_state, arm_ack_pending, battery_v, link_latency_s, killed (null: unknown)
  out  /diagnostics     link statistics: frames, bytes/s, utilisation, loss, rejected, heartbeat age,
                        round trip (TIMESYNC): rtt_min/median/p95/max_s, timesync_loss, link_latency_s
Service (std_srvs/Trigger): ~/kill  minimum pulses at once and DISARM, latched until the controller's
                        flight state has gone DISARMED and then armed again; works without the controller.
"""
from __future__ import annotations

import json
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from quad_common.config import ConfigError, param_names
from quad_common.ros_node import COMMAND_QOS, LATCHED_QOS, NodeParams, diagnostics, run_node, stamp_to_s
from quad_common.stalls import StallMeter

from .bridge import Bridge, BridgeParams
from .mavlink_link import Endpoint, KeyFileError, open_transport, read_key_file



def open_endpoint(lp, require_signed: bool | None = None) -> Endpoint:
    key = read_key_file(lp.key_file) if lp.key_file else None
    if lp.require_signed and key is None:
        raise KeyFileError("link.require_signed is true but link.key_file is empty")
    tr = open_transport(lp.transport, udp_local=lp.udp_local, udp_remote=lp.udp_remote,
                        serial_device=lp.serial_device, baud=lp.baud)
    return Endpoint(tr, lp.system_id, lp.component_id, key, lp.link_id,
                    lp.require_signed if require_signed is None else require_signed)


class BridgeNode(Node):
    def __init__(self):
        super().__init__("quad_bridge")
        self.params = NodeParams(self, BridgeParams, read_only=param_names(BridgeParams))
        p = self.params.value
        self.ep = open_endpoint(p.link)
        self.bridge = Bridge(p, self.ep)
        self.create_subscription(WrenchStamped, "command_wrench", self._on_command, COMMAND_QOS)
        self.create_subscription(String, "flight_state", self._on_state, LATCHED_QOS)
        self.pub_pulses = self.create_publisher(Float64MultiArray, "~/pulses", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.pub_vehicle = self.create_publisher(String, "vehicle_state", LATCHED_QOS)
        self._vehicle_last: dict | None = None
        self._vehicle_next = -math.inf
        self.create_service(Trigger, "~/kill", self._on_kill)
        self.loop_health = StallMeter(0.005)                     # how late the tick ran, and why
        self.create_timer(0.005, self._tick)
        self.create_timer(1.0, self._diagnostics)
        self._last_sent = 0
        where = p.link.udp_remote if p.link.transport == "udp" else f"{p.link.serial_device} @ {p.link.baud}"
        self.get_logger().info(f"up: {p.encoding} over {p.link.transport} to {where}, "
                               f"signing {'on' if self.ep.verifier else 'OFF'}")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_command(self, m: WrenchStamped) -> None:
        w = m.wrench
        stamp = stamp_to_s(m.header.stamp)
        if self.bridge.on_command(w.force.z, (w.torque.x, w.torque.y, w.torque.z), stamp, self._now(),
                                  time.monotonic()):
            self.pub_pulses.publish(Float64MultiArray(data=list(self.bridge.last_pulses_us)))

    def _on_state(self, m: String) -> None:
        old = self.bridge.flight_state
        self.bridge.on_flight_state(m.data, self._now())
        if m.data != old:
            self.get_logger().info(f"flight state {old} -> {m.data}")
            self.pub_pulses.publish(Float64MultiArray(data=list(self.bridge.last_pulses_us)))

    def _tick(self) -> None:
        self.loop_health.tick()
        now = self._now()
        self.bridge.tick(now)
        self._publish_vehicle(now)

    def _publish_vehicle(self, now: float, force: bool = False) -> None:
        vs = self.bridge.vehicle_state(now)
        key = {k: v for k, v in vs.items() if k not in ("stamp_s", "heartbeat_age_s")}
        if force or key != self._vehicle_last or now >= self._vehicle_next:
            self._vehicle_last = key
            self._vehicle_next = now + self.params.value.vehicle_state_period_s
            self.pub_vehicle.publish(String(data=json.dumps(vs)))

    def _on_kill(self, request, response):
        now = self._now()
        self.bridge.kill(now)
        self.pub_pulses.publish(Float64MultiArray(data=list(self.bridge.last_pulses_us)))
        self._publish_vehicle(now, force=True)
        self.get_logger().error("kill: minimum pulses and DISARM sent; commands are not forwarded until the "
                                "controller has disarmed and armed again")
        response.success, response.message = True, "minimum pulses and DISARM sent; latched until disarmed and re-armed"
        return response

    def _diagnostics(self) -> None:
        now = self._now()
        b, st = self.bridge, self.ep.stats
        p = self.params.value.link
        cap = self.ep.transport.capacity_bytes_per_s
        cap = p.capacity_bytes_per_s if not math.isfinite(cap) else min(cap, p.capacity_bytes_per_s)
        rate = st.bytes_per_s(now)
        hb = b.heartbeat_age_s(now)
        level = DiagnosticStatus.OK
        msg = f"{b.flight_state}, vehicle heartbeat {hb:.1f} s ago"
        if hb > 3.0:
            level, msg = DiagnosticStatus.ERROR, f"no vehicle heartbeat for {hb:.1f} s"
        elif st.rejected or b.counters.stale_dropped or b.counters.stamp_offset_dropped:
            level = DiagnosticStatus.WARN
        kv = {"flight_state": b.flight_state, "stage_armed": str(b.stage_armed),
              "frames_sent": str(st.frames_sent), "bytes_sent": str(st.bytes_sent), "bytes_per_s": f"{rate:.0f}",
              "utilisation": f"{rate / cap:.3f}", "capacity_bytes_per_s": f"{cap:.0f}",
              "frames_received": str(st.frames_received), "lost_from_vehicle": str(st.lost),
              "vehicle_heartbeat_age_s": f"{hb:.2f}", "commands": str(b.counters.commands),
              "commands_sent": str(b.counters.sent), "stale_dropped": str(b.counters.stale_dropped),
              "stamp_offset_dropped": str(b.counters.stamp_offset_dropped),
              "out_of_order_dropped": str(b.counters.out_of_order_dropped), "reanchored": str(b.counters.reanchored),
              "stamp_offset_s": f"{b.stamps.offset_s:.6f}",
              "last_stamp_minus_clock_s": "nan" if b.stamps.last_s is None else f"{b.stamps.last_s:.6f}",
              "busy_dropped": str(b.counters.busy_dropped + st.dropped_busy), "saturated": str(b.counters.saturated),
              "acks": str(b.counters.acks), "ack_failures": str(b.counters.ack_failures),
              "killed": str(b.killed), "kills": str(b.counters.kills), "killed_dropped": str(b.counters.killed_dropped)}
        kv.update({"stage_state": str(b.stage_state), "battery_v": "" if b.battery_voltage_v is None else
                   f"{b.battery_voltage_v:.3f}", "thrust_voltage_factor": f"{b.map.voltage_factor(b.battery_voltage_v):.4f}"})
        rtt = b.rtt.stats()
        kv.update({f"rtt_{k}_s": "" if math.isnan(v) else f"{v:.4f}" for k, v in
                   (("min", rtt.min_s), ("median", rtt.median_s), ("p95", rtt.p95_s), ("max", rtt.max_s))})
        kv.update({"timesync_answered": str(rtt.answered), "timesync_lost": str(rtt.lost),
                   "timesync_loss": "" if math.isnan(rtt.loss) else f"{rtt.loss:.3f}",
                   "link_latency_s": "" if b.link_latency_s is None else f"{b.link_latency_s:.4f}"})
        kv.update(self.loop_health.as_diagnostics())
        for r, n in b.stage_errors.items():
            kv[f"stage_errors_{r}"] = str(n)
        for r, n in st.rejected.items():
            kv[f"rejected_{r}"] = str(n)
        self.pub_diag.publish(diagnostics(f"{self.get_name()}: link", p.transport, level, msg, kv,
                                          self.get_clock().now().to_msg()))


def _leave_minimum_pulses(node: BridgeNode) -> None:
    """On the way out, the vehicle gets minimum pulses rather than whatever was last sent."""
    node.bridge.on_flight_state("DISARMED", node._now())


def main(args=None) -> int:
    return run_node(BridgeNode, "quad_bridge", args, on_exit=_leave_minimum_pulses,
                    config_errors=(ConfigError, KeyFileError, OSError), params_cls=BridgeParams)


if __name__ == "__main__":
    sys.exit(main())
