"""The controller's input log (topic ``~/input_log``): the order in which the controller handled its
motion capture and its watchdog ticks, with the two local times of each, so that a recorded flight
replays through the controller core exactly (``quadfly bag rerun``).

A bag holds every pose and twist with its stamp, but not what only the controller saw: when each was
received (``rx``: the monotonic receive clock the mocap age and the failsafe run on; ``now``: the ROS
clock), in which order the executor handled poses and twists of one burst, which of them never reached
it (best effort), and the watchdog ticks that changed something. The log gives exactly that, one event
per handled input:

    [kind, stamp_ns, rx_ns, now_ns, superseded]
        kind "p" pose, "t" twist (stamp_ns: its header stamp; rx_ns, now_ns: when DDS received it;
        superseded 1: a newer one was already in the queue, handled as such), "w" watchdog tick that
        produced a command or a transition (stamp_ns and superseded 0)

Events are published in batches (one String message, JSON ``{"i": index of the first event, "e": [...]}``),
at most ``BATCH`` events or ``FLUSH_S`` of receive time old: a few messages a second, not one per
sample. Requests (request_log.py) carry ``seq``, the number of events handled before them.
Times are integers in ns: the core gets ``rx_ns * 1e-9``, which the replay computes bit for bit.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

POSE, TWIST, TICK = "p", "t", "w"
KINDS = (POSE, TWIST, TICK)
BATCH = 32              # events per message at most
FLUSH_S = 0.1           # an event waits at most this long (receive clock) before it is published


@dataclass(frozen=True, slots=True)
class InputEvent:
    kind: str
    stamp_ns: int
    rx_ns: int
    now_ns: int
    superseded: int = 0


class InputLog:
    """Collects the events; ``add`` and ``due`` say when a batch is to be published (``take``)."""

    def __init__(self):
        self.count = 0                      # events handled so far (a request's ``seq``)
        self._pending: list[InputEvent] = []
        self._first = 0

    def add(self, kind: str, stamp_ns: int, rx_ns: int, now_ns: int, superseded: int = 0) -> bool:
        """Record one event; True when a batch is full."""
        if not self._pending:
            self._first = self.count
        self._pending.append(InputEvent(kind, stamp_ns, rx_ns, now_ns, superseded))
        self.count += 1
        return len(self._pending) >= BATCH

    def due(self, rx_ns: int) -> bool:
        return bool(self._pending) and rx_ns - self._pending[0].rx_ns >= FLUSH_S * 1e9

    def take(self) -> str:
        """The pending events as one message text, and forget them."""
        text = encode(self._first, self._pending)
        self._pending = []
        return text


def encode(first: int, events: list[InputEvent]) -> str:
    return json.dumps({"i": first, "e": [[e.kind, e.stamp_ns, e.rx_ns, e.now_ns, e.superseded] for e in events]},
                      separators=(",", ":"))


def decode(text: str) -> tuple[int, list[InputEvent]]:
    """(index of the first event, events). Raises ValueError naming what is wrong."""
    try:
        d = json.loads(text)
        first = int(d["i"])
        events = [InputEvent(str(k), int(s), int(r), int(n), int(w)) for k, s, r, n, w in d["e"]]
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"not an input-log record ({e}): {text[:80]!r}") from None
    bad = [e.kind for e in events if e.kind not in KINDS]
    if bad:
        raise ValueError(f"unknown input-log event kind {bad[0]!r}")
    return first, events


def assemble(batches: list[tuple[int, list[InputEvent]]]) -> tuple[list[InputEvent], str | None]:
    """The events of all batches in order, and what is wrong with them (None: complete from the first
    event). A log that does not start at event 0 or has a hole cannot order the replay."""
    out: list[InputEvent] = []
    for first, events in sorted(batches, key=lambda b: b[0]):
        if first != len(out):
            where = "starts at event" if not out else "misses events from"
            return out, f"input log {where} {len(out) if out else first}"
        out.extend(events)
    return out, None
