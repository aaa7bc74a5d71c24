"""The recorder's rules, without ROS: which topics, which subscription QoS for what the publishers
offer, which log time, when to flush. ``bag_node.RecorderNode`` feeds it the graph and the bytes."""
from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

from quad_common.config import Validated, param

from .bag_format import INFINITE_NS, BagError, qos
from .bag_writer import BagWriter


@dataclass(frozen=True)
class RecorderParams(Validated):
    """Node ``quad_recorder``."""

    bag_path: str = param("bag directory to create (strftime codes expand, e.g. flights/%Y%m%d_%H%M%S); "
                          "an existing path is refused")
    storage: str = param("mcap (Jazzy's default) or sqlite3", choices=("mcap", "sqlite3"))
    compression: str = param("MCAP chunk compression", choices=("none", "zstd", "lz4"))
    topics: str = param("topics to record, separated by spaces or commas; 'all': every topic on the graph")
    exclude_regex: str = param("topics matching this (Python re.search) are not recorded; '' : none")
    discovery_period_s: float = param("how often the graph is searched for new topics", "s", lo=0.01, hi=10.0)
    split_max_duration_s: float = param("start a new storage file after this much log time (0: never)", "s",
                                        lo=0.0, hi=3600.0)
    split_max_bytes: int = param("start a new storage file at this size (0: never)", "B", lo=0, hi=1000000000000)
    flush_period_s: float = param("MCAP: write the open chunk to disk this often; bounds what a kill -9 "
                                  "loses (sqlite3 commits every message)", "s", lo=0.0, hi=60.0)
    fsync: bool = param("fsync at every flush (MCAP) / synchronous=FULL (sqlite3): survive a power loss too")
    queue_depth: int = param("subscription history depth per topic", "", lo=1, hi=100000)
    progress_period_s: float = param("publish ~/progress (rosgraph_msgs/Clock: the log time of the newest message "
                                     "written) this often in log time, for a lockstep sim to wait on (0: never)",
                                     "s", lo=0.0, hi=10.0)
    take_period_s: float = param("take every recorded topic's queue in one pass at each /clock message and "
                                 "at least this often (wall time): no executor wake-up per message; 0: one "
                                 "executor callback per message", "s", lo=0.0, hi=1.0)

    def _validate(self) -> None:
        if not self.bag_path.strip():
            self._fail("bag_path", "must not be empty")
        try:
            re.compile(self.exclude_regex)
        except re.error as e:
            self._fail("exclude_regex", f"is not a regular expression: {e}")
        if not self.topic_list() and self.topics.strip() != "all":
            self._fail("topics", "must be 'all' or a list of topic names")
        for t in self.topic_list():
            if not t.startswith("/"):
                self._fail("topics", f"{t!r} is not an absolute topic name")

    def topic_list(self) -> list[str]:
        if self.topics.strip() == "all":
            return []
        return [t for t in re.split(r"[\s,]+", self.topics) if t]

    def resolved_path(self, now: float | None = None) -> Path:
        return Path(time.strftime(self.bag_path, time.localtime(now)))


@dataclass(frozen=True)
class OfferedQos:
    """What the graph reports one publisher offers (rclpy TopicEndpointInfo.qos_profile)."""

    reliable: bool
    transient_local: bool
    history: str = "unknown"        # discovery does not carry history and depth: the graph says unknown, 0
    depth: int = 0
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    lease_ns: int = INFINITE_NS


def subscription_qos(offered: list[OfferedQos]) -> tuple[bool, bool]:
    """(reliable, transient_local) of the subscription that matches every publisher and loses least,
    as rosbag2 adapts: reliable only if all publishers are; transient-local only if all are (so that
    latched state recorded before the recorder joined is delivered)."""
    if not offered:
        return True, False
    return all(o.reliable for o in offered), all(o.transient_local for o in offered)


class Recorder:
    """Owns the BagWriter. Log time: the node's clock in ns (sim time under /clock); messages that
    arrive before a simulated clock has started (time 0) are held and logged at its first value."""

    def __init__(self, params: RecorderParams, bag_path: Path | None = None, custom_data=None):
        self.params = params
        self.path = bag_path or params.resolved_path()
        self.writer = BagWriter(self.path, params.storage, params.compression, params.split_max_duration_s,
                                params.split_max_bytes, params.flush_period_s, params.fsync,
                                custom_data=custom_data)
        self._exclude = re.compile(params.exclude_regex) if params.exclude_regex else None
        self._wanted = set(params.topic_list())
        self._held: list[tuple[str, bytes]] = []
        self.refused: dict[str, str] = {}           # topic -> why it is not recorded
        self.received = 0

    def wants(self, topic: str) -> bool:
        if self.writer.has_topic(topic) or topic in self.refused:
            return False
        if self._wanted and topic not in self._wanted:
            return False
        return not (self._exclude and self._exclude.search(topic))

    def missing(self) -> list[str]:
        """Explicitly requested topics not yet seen on the graph."""
        return sorted(t for t in self._wanted if not self.writer.has_topic(t) and t not in self.refused)

    def add_topic(self, topic: str, msgtype: str, offered: list[OfferedQos]) -> tuple[bool, bool] | None:
        """Register the topic; the subscription QoS (reliable, transient_local), or None if refused."""
        try:
            self.writer.add_topic(topic, msgtype, [
                qos(o.reliable, o.transient_local, history=o.history, depth=o.depth, deadline_ns=o.deadline_ns,
                    lifespan_ns=o.lifespan_ns, liveliness=o.liveliness, lease_ns=o.lease_ns) for o in offered])
        except BagError as e:
            self.refused[topic] = str(e)
            return None
        return subscription_qos(offered)

    def on_message(self, topic: str, now_ns: int, data: bytes) -> None:
        self.received += 1
        if now_ns <= 0:
            self._held.append((topic, bytes(data)))
            return
        if self._held:
            for t, d in self._held:
                self.writer.write(t, now_ns, d)
            self._held.clear()
        self.writer.write(topic, now_ns, data)

    def poll(self) -> bool:
        return self.writer.poll()

    def close(self) -> Path:
        if self._held:
            for t, d in self._held:         # never got a clock: log at 0 rather than lose them
                self.writer.write(t, 0, d)
            self._held.clear()
        return self.writer.close()

    def counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self.writer.topics}
