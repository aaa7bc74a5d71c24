"""Timed replay, without ROS: which messages, on which topic, at what time (``bag_node.PlayerNode``
publishes them). The schedule maps bag log time to the player's clock:

    due_s(t_ns) = (t_ns - t_first_ns) / 1e9 / rate        t_first = bag start + start_offset_s

so the recorded spacing is kept, divided by ``rate``. With ``loop``, the selection plays again from the
same offset; ``/clock`` (when asked) carries the bag time of the message being played."""
from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass

from quad_common.config import Validated, param

from .bag_format import BagError
from .bag_reader import Bag


@dataclass(frozen=True)
class PlayerParams(Validated):
    """Node ``quad_player``."""

    bag_path: str = param("the bag directory to play")
    rate: float = param("playback speed factor (2: twice as fast)", "", lo=0.0, lo_open=True, hi=1000.0)
    start_offset_s: float = param("skip this much of the bag's beginning", "s", lo=0.0, hi=3600.0)
    topics: str = param("topics to play, separated by spaces or commas; 'all': every topic of the bag")
    remap: str = param("renames, 'from:=to' separated by spaces ('' : none)")
    loop: bool = param("play again from the offset when the end is reached")
    publish_clock: bool = param("publish /clock (bag time) while playing")
    clock_period_s: float = param("/clock period between messages (0: only with each message)", "s", lo=0.0, hi=3600.0)
    start_delay_s: float = param("wall time to wait before the first message (lets subscribers match)", "s",
                                 lo=0.0, hi=60.0)
    exit_at_end: bool = param("the node exits when the bag has been played (never with loop)")
    qos_depth: int = param("publishers' history depth (0: the recorded KEEP_LAST depth, else rosbag2's default, "
                           "10); a reliable subscriber that falls further behind misses messages", "",
                           lo=0, hi=100000)

    def _validate(self) -> None:
        if not self.bag_path.strip():
            self._fail("bag_path", "must not be empty")
        for r in self.remap.split():
            if r.count(":=") != 1 or not all(p.startswith("/") for p in r.split(":=")):
                self._fail("remap", f"{r!r} is not '/from:=/to'")
        if self.topics.strip() != "all":
            for t in self.topic_list():
                if not t.startswith("/"):
                    self._fail("topics", f"{t!r} is not an absolute topic name")

    def topic_list(self) -> list[str]:
        return [] if self.topics.strip() == "all" else [t for t in re.split(r"[\s,]+", self.topics) if t]

    def remaps(self) -> dict[str, str]:
        return dict(r.split(":=") for r in self.remap.split())


@dataclass(frozen=True)
class Planned:
    due_s: float            # seconds after the start of this pass, on the player's clock
    topic: str              # output topic (after remapping)
    source_topic: str
    t_ns: int               # bag log time
    data: bytes


class Schedule:
    def __init__(self, bag: Bag, params: PlayerParams):
        self.bag, self.params = bag, params
        wanted = params.topic_list()
        unknown = [t for t in wanted if t not in bag.topics]
        if unknown:
            raise BagError(f"{bag.path}: topics {unknown} are not in the bag (it has {sorted(bag.topics)})")
        self.topics = wanted or sorted(bag.topics)
        self.remaps = params.remaps()
        self.t_first_ns = bag.start_ns + int(round(params.start_offset_s * 1e9))
        self._shown = -1                # the last progress step shown
        if self.t_first_ns > bag.end_ns:
            raise BagError(f"{bag.path}: start_offset_s {params.start_offset_s} is past the bag's end "
                           f"({(bag.end_ns - bag.start_ns) / 1e9:.3f} s)")

    def out_topic(self, topic: str) -> str:
        return self.remaps.get(topic, topic)

    @property
    def span_ns(self) -> int:
        """Bag time one pass covers (rosbags' end time is one past the last message)."""
        return max(0, self.bag.end_ns - 1 - self.t_first_ns)

    def progress(self, t_ns: int, played: int, step: float = 0.1) -> str | None:
        """A progress line when the pass crosses the next ``step`` of its span (10 %, 20 %, ...), else None."""
        span = self.span_ns
        frac = 1.0 if span == 0 else min(1.0, (t_ns - self.t_first_ns) / span)
        k = int(frac / step + 1e-9)
        if k <= self._shown:
            return None
        self._shown = k
        return (f"{frac * 100:3.0f} %: {(t_ns - self.t_first_ns) / 1e9:.1f} of {span / 1e9:.1f} s of the bag, "
                f"{played} messages played")

    def one_pass(self) -> Iterator[Planned]:
        self._shown = -1
        r = self.params.rate
        for topic, t_ns, raw in self.bag.messages(self.topics):
            if t_ns < self.t_first_ns:
                continue
            yield Planned((t_ns - self.t_first_ns) / 1e9 / r, self.out_topic(topic), topic, t_ns, bytes(raw))


DEFAULT_DEPTH = 10      # rclcpp's default, what rosbag2's player offers (Rosbag2QoS::default_history)


def publisher_qos(profiles: list) -> tuple[bool, bool, int, str]:
    """(reliable, transient_local, depth, note) for replaying a topic with its recorded offered QoS.
    Several publishers with different QoS: reliable/volatile, which every subscriber can match. Depth:
    a recorded keep_last depth, else (the graph reports history unknown) rosbag2's default."""
    if not profiles:
        return True, False, DEFAULT_DEPTH, "no offered QoS recorded: reliable, volatile"
    keys = {(p.reliability.name, p.durability.name) for p in profiles}
    depth = max((p.depth for p in profiles if p.history.name == "KEEP_LAST" and p.depth > 0), default=DEFAULT_DEPTH)
    if len(keys) > 1:
        return True, False, depth, f"publishers offered {sorted(keys)}: reliable, volatile"
    rel, dur = keys.pop()
    return rel == "RELIABLE", dur == "TRANSIENT_LOCAL", depth, ""
