"""Link shaper: sits between the bridge and the vehicle and makes the link behave like a radio.

A pty ignores its baud rate and loopback UDP is perfect, so the shaper imposes, per direction:
bandwidth (bytes are serialised at ``bytes_per_s``; what does not fit in the queue of
``queue_bytes`` is dropped, like a radio's buffer), fixed latency plus uniform jitter, loss (per
chunk: a datagram, or what one read returned from a pty, which is one frame when frames are
written one at a time), corruption (one random bit flipped in a chunk) and garbage bytes injected
between chunks. Seeded. Two modes:

* ``udp``: listens on ``a_port`` (the bridge sends there) and ``b_port`` (the vehicle sends there);
  forwards a->b to ``b_remote`` and b->a to the last address heard on a;
* ``pty``: makes two pty pairs and prints (and optionally symlinks) the device paths to open on
  each side, e.g. the bridge's serial_device and the stage's.

Run as ``quad_link_shaper ...`` (a plain program, no ROS); ``--help`` lists the options.
"""
from __future__ import annotations

import argparse
import heapq
import os
import random
import select
import signal
import socket
import sys
import termios
import time
import tty
from dataclasses import dataclass


@dataclass(frozen=True)
class ShapeParams:
    bytes_per_s: float = float("inf")   # 57600 baud 8N1 = 5760 B/s
    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    corruption: float = 0.0
    garbage_per_s: float = 0.0          # mean rate of garbage bursts (1-32 random bytes)
    queue_bytes: int = 4096

    def __post_init__(self):
        for name in ("latency_s", "jitter_s", "loss", "corruption", "garbage_per_s"):
            v = getattr(self, name)
            if not (v >= 0.0) or (name in ("loss", "corruption") and v > 1.0):
                raise ValueError(f"{name} = {v!r}: must be >= 0 (and <= 1 for probabilities)")
        if not self.bytes_per_s > 0:
            raise ValueError(f"bytes_per_s = {self.bytes_per_s!r}: must be > 0")


class Direction:
    """One direction of the link: shaping decisions and the delivery schedule."""

    def __init__(self, p: ShapeParams, rng: random.Random):
        self.p = p
        self.rng = rng
        self.wire_free_at = 0.0
        self.heap: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.last_deliver = 0.0
        self.stats = {"chunks": 0, "bytes": 0, "lost": 0, "corrupted": 0, "garbage": 0, "overflow": 0}
        self._next_garbage = self._draw_garbage(time.monotonic())

    def _draw_garbage(self, now: float) -> float:
        g = self.p.garbage_per_s
        return now + self.rng.expovariate(g) if g > 0 else float("inf")

    def push(self, data: bytes, now: float) -> None:
        p, st = self.p, self.stats
        st["chunks"] += 1
        st["bytes"] += len(data)
        if p.loss and self.rng.random() < p.loss:
            st["lost"] += 1
            return
        if p.corruption and self.rng.random() < p.corruption:
            b = bytearray(data)
            i = self.rng.randrange(len(b))
            b[i] ^= 1 << self.rng.randrange(8)
            data = bytes(b)
            st["corrupted"] += 1
        self._schedule(data, now)

    def _schedule(self, data: bytes, now: float) -> None:
        p = self.p
        backlog = (self.wire_free_at - now) * p.bytes_per_s if self.wire_free_at > now else 0.0
        if backlog + len(data) > p.queue_bytes:
            self.stats["overflow"] += 1
            return
        start = max(now, self.wire_free_at)
        self.wire_free_at = start + len(data) / p.bytes_per_s
        deliver = self.wire_free_at + p.latency_s + (self.rng.uniform(0, p.jitter_s) if p.jitter_s else 0.0)
        deliver = max(deliver, self.last_deliver)      # a serial line does not reorder bytes
        self.last_deliver = deliver
        self._n += 1
        heapq.heappush(self.heap, (deliver, self._n, data))

    def due(self, now: float) -> list[bytes]:
        if now >= self._next_garbage:
            self._next_garbage = self._draw_garbage(now)
            self.stats["garbage"] += 1
            self._schedule(bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 32))), now)
        out = []
        while self.heap and self.heap[0][0] <= now:
            out.append(heapq.heappop(self.heap)[2])
        return out

    def next_time(self) -> float:
        return min(self.heap[0][0] if self.heap else float("inf"), self._next_garbage)


def _raw_pty() -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    attrs = termios.tcgetattr(slave)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(slave, termios.TCSANOW, attrs)
    os.set_blocking(master, False)
    return master, os.ttyname(slave)


def run(mode: str, a2b: ShapeParams, b2a: ShapeParams, seed: int, *, a_port=0, b_port=0, b_remote=None,
        link_a=None, link_b=None, ready_file=None, duration_s=float("inf")) -> dict:
    rng = random.Random(seed)
    dirs = {"a2b": Direction(a2b, rng), "b2a": Direction(b2a, rng)}
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    if mode == "udp":
        sa = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sa.bind(("127.0.0.1", a_port))
        sb = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sb.bind(("127.0.0.1", b_port))
        for s in (sa, sb):
            s.setblocking(False)
        peer_a = [None]
        info = {"a": f"127.0.0.1:{sa.getsockname()[1]}", "b": f"127.0.0.1:{sb.getsockname()[1]}"}

        def read(fd_sock):
            try:
                data, addr = fd_sock.recvfrom(65536)
            except BlockingIOError:
                return None
            if fd_sock is sa:
                peer_a[0] = addr
            return data

        def write(direction, data):
            if direction == "a2b" and b_remote:
                sb.sendto(data, b_remote)
            elif direction == "b2a" and peer_a[0]:
                sa.sendto(data, peer_a[0])
        srcs = {sa: "a2b", sb: "b2a"}
    else:
        ma, pa = _raw_pty()
        mb, pb = _raw_pty()
        for path, link in ((pa, link_a), (pb, link_b)):
            if link:
                if os.path.lexists(link):
                    os.unlink(link)
                os.symlink(path, link)
        info = {"a": link_a or pa, "b": link_b or pb}

        def read(fd):
            try:
                return os.read(fd, 4096)
            except (BlockingIOError, OSError):
                return None

        def write(direction, data):
            try:
                os.write(mb if direction == "a2b" else ma, data)
            except OSError:
                pass
        srcs = {ma: "a2b", mb: "b2a"}
    if ready_file:
        with open(ready_file + ".tmp", "w") as f:
            f.write(f"{info['a']}\n{info['b']}\n")
        os.replace(ready_file + ".tmp", ready_file)
    print(f"shaper {mode}: side a {info['a']}  side b {info['b']}", flush=True)
    t_end = time.monotonic() + duration_s
    while not stop and time.monotonic() < t_end:
        now = time.monotonic()
        wait = max(0.0, min(0.05, min(d.next_time() for d in dirs.values()) - now))
        r, _, _ = select.select(list(srcs), [], [], wait)
        now = time.monotonic()
        for s in r:
            data = read(s)
            if data:
                dirs[srcs[s]].push(data, now)
        for name, d in dirs.items():
            for chunk in d.due(now):
                write(name, chunk)
    return {k: d.stats for k, d in dirs.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="quad_link_shaper", description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=("udp", "pty"))
    ap.add_argument("--baud", type=float, default=0.0, help="impose this serial rate (8N1: baud/10 B/s); 0: none")
    ap.add_argument("--latency", type=float, default=0.0, help="fixed one-way latency [s]")
    ap.add_argument("--jitter", type=float, default=0.0, help="uniform extra latency in [0, jitter] [s]")
    ap.add_argument("--loss", type=float, default=0.0, help="probability a chunk is lost")
    ap.add_argument("--corruption", type=float, default=0.0, help="probability a chunk has a bit flipped")
    ap.add_argument("--garbage", type=float, default=0.0, help="garbage bursts per second")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--a-port", type=int, default=0, help="udp: port the bridge sends to")
    ap.add_argument("--b-port", type=int, default=0, help="udp: port the vehicle sends to")
    ap.add_argument("--b-remote", default="", help="udp: host:port of the vehicle")
    ap.add_argument("--link-a", help="pty: symlink to create for side a (the bridge's serial device)")
    ap.add_argument("--link-b", help="pty: symlink to create for side b (the vehicle's serial device)")
    ap.add_argument("--ready-file", help="write the two endpoints here once listening")
    ap.add_argument("--duration", type=float, default=float("inf"))
    a = ap.parse_args(argv)
    try:
        p = ShapeParams(bytes_per_s=a.baud / 10.0 if a.baud > 0 else float("inf"), latency_s=a.latency,
                        jitter_s=a.jitter, loss=a.loss, corruption=a.corruption, garbage_per_s=a.garbage)
    except ValueError as e:
        print(f"quad_link_shaper: {e}", file=sys.stderr)
        return 2
    remote = None
    if a.b_remote:
        h, port = a.b_remote.rsplit(":", 1)
        remote = (h, int(port))
    stats = run(a.mode, p, p, a.seed, a_port=a.a_port, b_port=a.b_port, b_remote=remote, link_a=a.link_a,
                link_b=a.link_b, ready_file=a.ready_file, duration_s=a.duration)
    print(f"shaper stats: {stats}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
