"""Stamps made on another computer's clock, judged on this one: one rule for the controller's motion
capture input (quad_sosm_control/mocap_input.py) and the bridge's commands (quad_bridge/bridge.py).

The offset of a stamp is ``stamp_s - clock_s``, the local clock at its arrival. With ``estimate`` the
constant part of it (the mocap PC's clock ahead of or behind this one, vrpn_mocap
``use_vrpn_timestamps``; plus the usual delivery latency) is the median of the last ``window``
recorded offsets, and is removed; without it the offset is 0 (the clocks are synchronised). A stamp
whose offset differs from that by more than ``max_offset_s`` is refused: by the caller, under its own
reason. What is safety-relevant (the mocap age, a command's freshness after a gap) is measured on the
local receive clock by the callers, never on the stamps.
"""
from __future__ import annotations

from bisect import insort
from collections import deque


class StampOffset:
    def __init__(self, max_offset_s: float, estimate: bool, window: int):
        self.max_offset_s = max_offset_s
        self.estimate = estimate
        self.window = window
        self.last_s: float | None = None          # the last recorded stamp - clock
        self._recent: deque[float] = deque()      # recorded offsets, arrival order
        self._sorted: list[float] = []            # the same, sorted (the median)

    def configure(self, max_offset_s: float, estimate: bool, window: int) -> None:
        """New settings (a parameter change); the recorded offsets are kept."""
        self.max_offset_s, self.estimate, self.window = max_offset_s, estimate, window
        self._trim()

    @property
    def offset_s(self) -> float:
        """The constant offset removed (stamp - local clock): the median estimate, or 0."""
        if not self.estimate or not self._sorted:
            return 0.0
        return self._sorted[len(self._sorted) // 2]

    def check(self, stamp_s: float, clock_s: float, record: bool = True) -> bool:
        """Is this stamp within max_offset_s of the local clock plus the offset? ``record`` adds its
        offset to the estimate (before judging it: the first stamps of a clock 3 s off are accepted
        with the estimate)."""
        off = stamp_s - clock_s
        if record:
            self.last_s = off
            if self.estimate:
                self._recent.append(off)
                insort(self._sorted, off)
                self._trim()
        return abs(off - self.offset_s) <= self.max_offset_s

    def local_s(self, stamp_s: float) -> float:
        """A stamp brought onto the local clock."""
        return stamp_s - self.offset_s

    def explain(self, what: str, setting: str) -> str | None:
        """Why the last recorded stamp was refused, in words (None when nothing recorded)."""
        if self.last_s is None:
            return None
        ahead = self.last_s - self.offset_s
        return (f"{what} stamps {abs(ahead):.2f} s {'ahead of' if ahead > 0 else 'behind'} this computer's clock "
                f"({setting}max_stamp_offset_s = {self.max_offset_s}): synchronise the clocks or set "
                f"{setting}estimate_stamp_offset")

    def _trim(self) -> None:
        while len(self._recent) > self.window:
            self._sorted.remove(self._recent.popleft())
