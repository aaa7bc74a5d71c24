"""The stage firmware driven by a script (quad_bringup.stage_bench), the simulator's stage config, and a
loopback link for tests that step both ends on one clock."""
import collections
import select
import time

from quad_bringup.stage_bench import (BAD_HEADERS, HOVER, KEY, OTHER_KEY, TS0, Gcs, ScriptedStage, armed_stage, bad_header_loss,  # noqa: F401
                                      flood_frames, flood_motors_off, genuine_stream, stage_cfg)
from quad_sim_node.pwm_stage import stage_core  # noqa: F401


class SequencedUdp:
    """A UdpTransport (real loopback sockets) whose reads first wait until every datagram its peer has
    written is in, for tests that step both ends on one clock. Loopback delivers inside sendto as a rule,
    but the kernel may leave it to ksoftirqd, a thread like any other on a loaded host: without this, a
    late datagram would be read one or more steps of the stepped clock later than it was sent."""

    def __init__(self, inner, wait_s: float = 10.0):
        self.inner, self.wait_s = inner, wait_s
        self.peer: SequencedUdp | None = None
        self.written = 0        # datagrams handed to the socket
        self.arrived = 0        # datagrams taken from the socket
        self._queue: collections.deque[bytes] = collections.deque()
        self.capacity_bytes_per_s = inner.capacity_bytes_per_s

    @staticmethod
    def pair(a, b) -> tuple["SequencedUdp", "SequencedUdp"]:
        sa, sb = SequencedUdp(a), SequencedUdp(b)
        sa.peer, sb.peer = sb, sa
        return sa, sb

    @property
    def local_port(self) -> int:
        return self.inner.local_port

    def write(self, data: bytes) -> bool:
        ok = self.inner.write(data)
        self.written += bool(ok)
        return ok

    def busy(self) -> bool:
        return self.inner.busy()

    def _take(self) -> None:
        while True:
            try:
                data, addr = self.inner.sock.recvfrom(65536)
            except (BlockingIOError, OSError):
                return
            if self.inner.remote is None:
                self.inner.remote = addr          # as UdpTransport: replies go to the last sender
            self._queue.append(data)
            self.arrived += 1

    def read(self, max_bytes: int) -> bytes:
        """As UdpTransport.read (whole datagrams until at least ``max_bytes``), once all are in."""
        end = time.monotonic() + self.wait_s
        self._take()
        while self.peer is not None and self.arrived < self.peer.written:
            assert time.monotonic() < end, f"{self.peer.written - self.arrived} datagram(s) never arrived"
            select.select([self.inner.sock], [], [], 0.01)
            self._take()
        out = bytearray()
        while self._queue and len(out) < max_bytes:
            out += self._queue.popleft()
        return bytes(out)

    def close(self) -> None:
        self.inner.close()
