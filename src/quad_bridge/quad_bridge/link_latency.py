"""Round-trip time of the vehicle link, measured with MAVLink TIMESYNC (#111). No ROS imports.

A request is ``TIMESYNC(tc1=0, ts1=t)`` with ``t`` this side's clock [ns]; the stage answers
``TIMESYNC(tc1=its clock, ts1=t)`` (firmware/pwm_stage/stage_core.py), so the answer names the request
it belongs to, and RTT = now - ts1 needs no clock of the vehicle's. A request not answered within
``timeout_s`` is lost. Statistics over the last ``window`` requests:

* RTT min / median / p95 / max [s] of the answered ones, loss = lost / (answered + lost);
* the one-way latency is RTT median / 2: the link is taken as symmetric (a radio pair is; a link
  whose directions differ needs the stage's clock, which TIMESYNC's tc1 gives but which is not used
  here). This is the radio's share of the loop delay: it adds to the motion-capture latency
  (docs/real-flight.md, ``gains check --latency``).

Used by the bridge in flight (one request every ``timesync_period_s``) and by ``quadfly link probe``.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


def percentile(sorted_values: list[float], q: float) -> float:
    """Linear interpolation between closest ranks (numpy's default), of an ascending list."""
    if not sorted_values:
        return math.nan
    x = q * (len(sorted_values) - 1)
    i = int(math.floor(x))
    j = min(i + 1, len(sorted_values) - 1)
    return sorted_values[i] + (sorted_values[j] - sorted_values[i]) * (x - i)


@dataclass(frozen=True)
class RttStats:
    answered: int
    lost: int
    min_s: float
    median_s: float
    p95_s: float
    max_s: float

    @property
    def loss(self) -> float:
        n = self.answered + self.lost
        return self.lost / n if n else math.nan

    @property
    def one_way_s(self) -> float | None:
        """RTT median / 2 (a symmetric link), None before the first answer."""
        return None if not self.answered else self.median_s / 2.0

    def as_dict(self) -> dict:
        return {"answered": self.answered, "lost": self.lost, "loss": self.loss, "rtt_min_s": self.min_s,
                "rtt_median_s": self.median_s, "rtt_p95_s": self.p95_s, "rtt_max_s": self.max_s,
                "one_way_s": self.one_way_s}


class RttMeter:
    """Outstanding TIMESYNC requests and the outcomes of the last ``window`` of them."""

    def __init__(self, timeout_s: float, window: int):
        if not (timeout_s > 0.0 and math.isfinite(timeout_s)):
            raise ValueError(f"RttMeter timeout_s = {timeout_s!r}: must be a finite number > 0")
        if window < 1:
            raise ValueError(f"RttMeter window = {window!r}: must be >= 1")
        self.timeout_s = timeout_s
        self._pending: dict[int, float] = {}            # ts1 [ns] -> sent at [s]
        self._outcomes: deque[float | None] = deque(maxlen=window)   # RTT [s], or None: lost
        self.sent = 0
        self.unmatched = 0                              # answers to no request of ours (late, or another's)

    def request(self, now_s: float) -> int:
        """The ts1 [ns] to send in a new request; distinct for every request of this meter."""
        self.expire(now_s)
        ts1 = int(round(now_s * 1e9))
        while ts1 in self._pending:
            ts1 += 1
        self._pending[ts1] = now_s
        self.sent += 1
        return ts1

    def answer(self, ts1_ns: int, now_s: float) -> float | None:
        """An answer (tc1 != 0) echoing ``ts1_ns``: its RTT [s], or None when it matches no outstanding request."""
        t0 = self._pending.pop(ts1_ns, None)
        if t0 is None:
            self.unmatched += 1
            return None
        rtt = now_s - t0
        self._outcomes.append(rtt)
        return rtt

    def expire(self, now_s: float) -> None:
        for ts1, t0 in list(self._pending.items()):
            if now_s - t0 > self.timeout_s:
                del self._pending[ts1]
                self._outcomes.append(None)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def stats(self) -> RttStats:
        rtts = sorted(r for r in self._outcomes if r is not None)
        lost = sum(1 for r in self._outcomes if r is None)
        if not rtts:
            return RttStats(0, lost, math.nan, math.nan, math.nan, math.nan)
        return RttStats(len(rtts), lost, rtts[0], percentile(rtts, 0.5), percentile(rtts, 0.95), rtts[-1])
