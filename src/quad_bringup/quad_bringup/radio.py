"""The radio between a ground-station controller and the vehicle, for the offline loops (the bench,
the offline flight): each command arrives latency ± jitter after it was sent (uniform), never before
the one sent before it (a serial link does not reorder), or is lost. Seeded. The real link and its
emulator are ``quad_bridge`` (``quad_link_shaper`` shapes the bytes the same way)."""
from __future__ import annotations

import math
import random
from dataclasses import dataclass


@dataclass(frozen=True)
class Link:
    latency_s: float = 0.0     # one way, mean
    jitter_s: float = 0.0      # the latency varies uniformly by ± this
    loss: float = 0.0          # probability a command is lost


class Radio:
    def __init__(self, link: Link, seed: int):
        self.link = link
        self._rng = random.Random(10007 * seed + 1)
        self._queue: list[tuple[float, object]] = []
        self._last = -math.inf
        self.sent = self.lost = 0

    def send(self, t_s: float, command) -> None:
        k = self.link
        self.sent += 1
        if k.loss and self._rng.random() < k.loss:
            self.lost += 1
            return
        t = t_s + k.latency_s + (self._rng.uniform(-k.jitter_s, k.jitter_s) if k.jitter_s else 0.0)
        self._last = max(t, self._last)
        self._queue.append((self._last, command))

    @property
    def next_arrival_s(self) -> float:
        return self._queue[0][0] if self._queue else math.inf

    def arrived(self, t_s: float) -> list:
        out = []
        while self._queue and self._queue[0][0] <= t_s + 1e-9:
            out.append(self._queue.pop(0)[1])
        return out
