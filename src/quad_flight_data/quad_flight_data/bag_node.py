"""ROS 2 nodes of flight data: the only file here touching rclpy.

quad_recorder  records topics of the graph into a rosbag2 bag (recorder.py, bag_writer.py):
               subscribes raw (no deserialisation) with a QoS matching what the publishers offer;
               out /diagnostics (per-topic counts, refused topics, file). SIGINT/SIGTERM close the bag.
quad_player    plays a bag onto the graph with its recorded timing and QoS (player.py), optional /clock.
"""
from __future__ import annotations

import importlib
import struct
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from quad_common.ros_node import (NeverExecuted, NodeParams, diagnostics, quiet_publisher, quiet_subscription, run_node,
                                  take_queued)
from quad_common import cdr
from quad_common.config import ConfigError
from quad_common.executor_node import make_executor

from .bag_format import BagError
from .bag_reader import Bag
from .player import PlayerParams, Schedule, publisher_qos
from .recorder import OfferedQos, Recorder, RecorderParams


def message_class(msgtype: str):
    """geometry_msgs/msg/PoseStamped -> the Python class, or None when that package is not installed."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        return None


def _qos(reliable: bool, transient_local: bool, depth: int) -> QoSProfile:
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=depth)


def offered_qos(q) -> OfferedQos:
    """The graph's report of a publisher's QoS, as rosbag2 records it (history and depth as reported:
    unknown and 0 with Fast DDS)."""
    return OfferedQos(q.reliability == ReliabilityPolicy.RELIABLE, q.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                      q.history.name.lower(), int(q.depth), q.deadline.nanoseconds, q.lifespan.nanoseconds,
                      q.liveliness.name.lower(), q.liveliness_lease_duration.nanoseconds)


def clock_cdr_ns(data: bytes) -> int | None:
    """rosgraph_msgs/Clock from its CDR bytes: the encapsulation header (byte 1: 1 little, 0 big endian),
    then builtin_interfaces/Time (int32 sec, uint32 nanosec); None if it is not that."""
    if len(data) < 12 or data[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec



class RecorderNode(Node):
    def __init__(self):
        super().__init__("quad_recorder")
        self.params = NodeParams(self, RecorderParams, read_only=tuple(f for f in RecorderParams.__dataclass_fields__))
        p = self.params.value
        self.rec = Recorder(p, custom_data={"recorded_by": "quad_recorder"})
        self._subs = {}
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10, event_callbacks=quiet_publisher())
        self.create_timer(p.discovery_period_s, self._discover)
        self.create_timer(max(0.01, min(0.1, p.flush_period_s or 0.1)), self.rec.poll)
        self.create_timer(1.0, self._diagnostics)
        # take_period_s: the recorded subscriptions but /clock stay out of the executor's wait set (a group
        # that never runs) and are taken in one pass at each /clock and on a wall-clock timer (a flight
        # without /clock, the realtime one): the executor's wait-set rebuild per message
        # was most of the recorder's CPU at ~1000 messages per simulated second (docs/benchmarks.md).
        self._passive = NeverExecuted() if p.take_period_s > 0.0 else None
        if self._passive is not None:
            self.create_timer(p.take_period_s, self._take_all, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        # How far the bag has got, for a lockstep simulator (lockstep_recorder_max_lag_s) to wait on: a
        # recorder behind by more than a reliable publisher's KEEP_LAST depth loses messages.
        self.pub_progress = (self.create_publisher(Clock, "~/progress", 10, event_callbacks=quiet_publisher())
                             if p.progress_period_s > 0.0 else None)
        self._next_progress_ns = 0
        self._discover()
        self.get_logger().info(f"recording into {self.rec.path} ({p.storage}), topics: {p.topics}")

    def _take_all(self) -> None:
        """take_period_s: every recorded topic's queue, /clock first (the ~/progress it moves then trails
        what the other topics' queues held), all with one log time (this node's clock now). Run at each
        /clock message (lockstep) and every take_period_s of wall time (a flight without /clock)."""
        now_ns = self.get_clock().now().nanoseconds
        for topic in sorted(self._subs, key=lambda t: t != "/clock"):
            self._drain(topic, now_ns)

    def _drain(self, topic: str, now_ns: int) -> None:
        """Every message the topic's queue holds now, raw, in order, with the log time ``now_ns``."""
        for data, _ in take_queued(self._subs[topic], raw=True):
            self._write(topic, now_ns, data)

    def _on_message(self, topic: str, data) -> None:
        """One message from the executor, then the rest of that topic's backlog taken here: the executor
        rebuilds its wait set (~100-300 us of Python) for every message it hands out, and a recorder
        behind by a few periods holds several per topic (docs/benchmarks.md, "Where the lockstep
        mission's time goes"). Not /clock (below). Same order per topic, same log time (this node's clock when taken)."""
        now_ns = self.get_clock().now().nanoseconds
        self._write(topic, now_ns, data)
        if self._passive is not None and topic == "/clock":
            self._take_all()             # lockstep: one pass per simulated step, not a wake-up per message
            return
        if topic not in self._subs or topic == "/clock":
            return      # /clock one at a time: ~/progress must not run ahead of the other topics' backlog
        self._drain(topic, now_ns)

    def _write(self, topic: str, now_ns: int, data) -> None:
        self.rec.on_message(topic, now_ns, data)
        if topic == "/clock" and self.pub_progress is not None:
            # Progress is the newest /clock written (its content, not this node's clock, which its own
            # /clock subscription may have moved on before the backlog of the other topics was taken).
            t_ns = clock_cdr_ns(data)
            if t_ns is not None and t_ns >= self._next_progress_ns:
                self._next_progress_ns = t_ns + int(self.params.value.progress_period_s * 1e9)
                self.pub_progress.publish(cdr.encode_clock(*divmod(t_ns, 1_000_000_000)))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if not self.rec.wants(topic):
                continue
            pubs = [i for i in self.get_publishers_info_by_topic(topic) if i.node_name != self.get_name()]
            if not pubs:
                continue                         # nothing to record yet: look again later
            if len(types) != 1:
                self.rec.refused[topic] = f"several types on one topic: {types}"
                self.get_logger().warning(f"not recording {topic}: {self.rec.refused[topic]}")
                continue
            cls = message_class(types[0])
            if cls is None:
                self.rec.refused[topic] = f"type {types[0]} is not installed"
                self.get_logger().warning(f"not recording {topic}: {self.rec.refused[topic]}")
                continue
            offered = [offered_qos(i.qos_profile) for i in pubs]
            sub_qos = self.rec.add_topic(topic, types[0], offered)
            if sub_qos is None:
                self.get_logger().warning(f"not recording {topic}: {self.rec.refused[topic]}")
                continue
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self._on_message(t, data),
                _qos(*sub_qos, self.rec.params.queue_depth), raw=True,
                callback_group=self._passive if topic != "/clock" else None,   # /clock wakes the executor
                event_callbacks=quiet_subscription())     # QoS chosen from the offers: nothing to warn of; ~40 fewer waitables per wake-up
            self.get_logger().info(f"recording {topic} ({types[0]}, {'reliable' if sub_qos[0] else 'best effort'}"
                                   f"{', transient local' if sub_qos[1] else ''})")

    def _diagnostics(self) -> None:
        counts = self.rec.counts()
        kv = {f"count {t}": str(n) for t, n in counts.items()}
        kv.update({f"refused {t}": why for t, why in self.rec.refused.items()})
        kv["bag"] = str(self.rec.path)
        kv["files"] = str(len(self.rec.writer.info.files))
        missing = self.rec.missing()
        level = DiagnosticStatus.WARN if (missing or self.rec.refused) else DiagnosticStatus.OK
        msg = f"{sum(counts.values())} messages on {len(counts)} topics"
        if missing:
            msg += f"; not yet seen: {' '.join(missing)}"
        self.pub_diag.publish(diagnostics(f"{self.get_name()}: recording", str(self.rec.path), level, msg, kv,
                                          self.get_clock().now().to_msg()))

    def close(self) -> None:
        if self._passive is not None:
            try:
                self._take_all()         # what the queues still hold
            except Exception as e:       # the context may be gone already: what was taken is kept
                print(f"[quad_recorder] last take failed: {e}", file=sys.stderr)
        path = self.rec.close()
        # the context is already shut down here: rosout is gone, stderr is not
        print(f"[quad_recorder] closed {path}: {sum(self.rec.counts().values())} messages", file=sys.stderr)


class PlayerNode(Node):
    def __init__(self):
        super().__init__("quad_player")
        self.params = NodeParams(self, PlayerParams, read_only=tuple(f for f in PlayerParams.__dataclass_fields__))
        p = self.params.value
        self.bag = Bag(p.bag_path)
        self.schedule = Schedule(self.bag, p)
        self.pubs = {}
        for w in self.bag.warnings:
            self.get_logger().warning(w)
        for topic in self.schedule.topics:
            meta = self.bag.topics[topic]
            cls = message_class(meta.msgtype)
            if cls is None:
                self.get_logger().warning(f"{self.bag.path}: not playing {topic}: type {meta.msgtype} "
                                          "is not installed")
                continue
            reliable, latched, depth, note = publisher_qos(meta.offered_qos)
            depth = p.qos_depth or depth
            if note:
                self.get_logger().warning(f"{topic}: {note}")
            out = self.schedule.out_topic(topic)
            self.pubs[topic] = self.create_publisher(cls, out, _qos(reliable, latched, depth))
        self.pub_clock = self.create_publisher(Clock, "/clock", 10) if p.publish_clock else None
        self.played = 0
        self._last_clock_ns = -1
        self.get_logger().info(f"playing {self.bag.path}: {len(self.pubs)} topics at rate {p.rate}")

    def _publish_clock(self, t_ns: int) -> None:
        """Bag time, never backwards (between messages it runs with the wall clock, capped at the
        time of the message due next)."""
        if t_ns <= self._last_clock_ns:
            return
        self._last_clock_ns = t_ns
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.pub_clock.publish(c)

    def play(self, executor_spin_once) -> None:
        p = self.params.value
        end = time.monotonic() + p.start_delay_s
        while time.monotonic() < end:
            executor_spin_once(0.05)
        while True:
            t0 = time.monotonic()
            last_clock = -1e9
            for m in self.schedule.one_pass():
                due = t0 + m.due_s
                while True:
                    now = time.monotonic()
                    if self.pub_clock is not None and p.clock_period_s and now - last_clock >= p.clock_period_s:
                        # bag time now, between messages
                        self._publish_clock(min(m.t_ns, self.schedule.t_first_ns + int((now - t0) * p.rate * 1e9)))
                        last_clock = now
                    if now >= due:
                        break
                    executor_spin_once(min(due - now, p.clock_period_s or 0.05, 0.05))
                if self.pub_clock is not None:
                    self._publish_clock(m.t_ns)
                pub = self.pubs.get(m.source_topic)
                if pub is not None:
                    pub.publish(m.data)
                    self.played += 1
                line = self.schedule.progress(m.t_ns, self.played)
                if line is not None:
                    self.get_logger().info(line)
            if not p.loop:
                break
            self._last_clock_ns = -1        # a new pass: time starts again (as rosbag2 --loop)
        self.get_logger().info(f"played {self.played} messages")


def _spin_player(node: PlayerNode) -> None:
    import rclpy
    ex = make_executor()
    ex.add_node(node)
    try:
        node.play(lambda t: ex.spin_once(timeout_sec=t))
        if not node.params.value.exit_at_end:
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
    finally:
        ex.remove_node(node)


def recorder_main(args=None) -> int:
    return run_node(RecorderNode, "quad_recorder", args, on_exit=lambda n: n.close(),
                    config_errors=(ConfigError, BagError), params_cls=RecorderParams)


def player_main(args=None) -> int:
    return run_node(PlayerNode, "quad_player", args, spin=_spin_player, config_errors=(ConfigError, BagError),
                    params_cls=PlayerParams)


if __name__ == "__main__":
    sys.exit(recorder_main())
