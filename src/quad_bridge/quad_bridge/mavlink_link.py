"""MAVLink 2 over serial (pyserial) or UDP, signed, with link statistics. No ROS imports.

pymavlink's own receive-side signing updates a stream's timestamp *before* it checks the signature,
so one forged frame with a future timestamp locks out the real stream. Here pymavlink parses
without a key, and ``SignatureVerifier`` checks each signed frame's SHA-256 signature first and only
then advances that stream's timestamp (MAVLink 2 signing: stream = (link id, system, component)).

Frames sent by this side are signed by pymavlink (that path is fine): 13 bytes per frame.
"""
from __future__ import annotations

import hashlib
import os
import socket
import stat
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")          # before pymavlink is imported: MAVLink 2
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
# At most this much is read per receive: more than a second of a 57 600-baud radio, and a bound on the
# work of one call under a flood (a socket that is never empty must not stall the caller).
MAX_READ_BYTES = 8192


class KeyFileError(ValueError):
    pass


def read_key_file(path: str | Path) -> bytes:
    """A 32-byte signing key: a file of 64 hex characters (and a newline), as ``write_key_file`` makes it,
    or of 32 raw bytes. Refuses a file others can read."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError as e:
        raise KeyFileError(f"{path}: cannot read the signing key: {e.strerror}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(f"{path}: signing key is readable by others (mode {stat.S_IMODE(st.st_mode):o}); "
                           f"chmod 600 {path}")
    raw = path.read_bytes()
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode())
        except ValueError:
            pass
    if len(raw) == 32:
        return raw
    raise KeyFileError(f"{path}: a signing key is 32 bytes (or 64 hex characters), found {len(raw)} bytes")


def write_key_file(path: str | Path, key: bytes | None = None, force: bool = False) -> bytes:
    """Create a key file (mode 600): 64 hex characters of a new random 32-byte key (or ``key``) and a
    newline. An existing file is the key paired with a vehicle: refused unless ``force``."""
    key = key if key is not None else os.urandom(32)
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{path} exists (the key paired with a vehicle?): not overwritten; "
                           f"use --force to replace it") from None
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(path, 0o600)
    return key


def mavlink_time_10us(now_s: float | None = None) -> int:
    """MAVLink signing time: 10 µs units since 2015-01-01 00:00:00 UTC."""
    return int(((time.time() if now_s is None else now_s) - 1420070400.0) * 100_000)


class SignatureVerifier:
    """Verify, then update: a frame is accepted only if its signature is good and its timestamp is
    newer than the last accepted one of its stream."""

    def __init__(self, key: bytes, max_new_stream_age_s: float = 60.0):
        self.key = key
        self.streams: dict[tuple[int, int, int], int] = {}
        self.max_new_stream_age_s = max_new_stream_age_s

    def check(self, frame: bytes) -> str | None:
        """None when accepted, else the reason: unsigned, bad_signature, replayed, stale_stream."""
        if len(frame) < 12 or frame[0] != 0xFD or not (frame[2] & IFLAG_SIGNED):
            return "unsigned"
        link_id = frame[-13]
        tlow, thigh = struct.unpack("<IH", frame[-12:-6])
        ts = tlow + (thigh << 32)
        sig = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if sig != frame[-6:]:
            return "bad_signature"
        key = (link_id, frame[5], frame[6])
        last = self.streams.get(key)
        if last is not None and ts <= last:
            return "replayed"
        if last is None and ts < mavlink_time_10us() - self.max_new_stream_age_s * 100_000:
            return "stale_stream"
        self.streams[key] = ts
        return None


# --- transports -------------------------------------------------------------------------------------
class UdpTransport:
    """Datagrams to ``remote``; received from anyone, replies go to the last sender if no remote."""

    def __init__(self, local: tuple[str, int], remote: tuple[str, int] | None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(local)
        self.sock.setblocking(False)
        self.remote = remote
        self.capacity_bytes_per_s = float("inf")

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def write(self, data: bytes) -> bool:
        if self.remote is None:
            return False
        try:
            self.sock.sendto(data, self.remote)
            return True
        except (BlockingIOError, OSError):
            return False

    def busy(self) -> bool:
        return False

    def read(self, max_bytes: int) -> bytes:
        """Datagrams that have arrived, whole, until at least ``max_bytes`` (the rest stays queued)."""
        out = bytearray()
        while len(out) < max_bytes:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, OSError):
                break
            out += data
            if self.remote is None:
                self.remote = addr
        return bytes(out)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class SerialTransport:
    """A serial device (a radio such as an XBee, or a pty). 8N1: 10 bits per byte."""

    def __init__(self, device: str, baud: int):
        import serial   # pyserial
        self.port = serial.Serial(device, baudrate=baud, timeout=0, write_timeout=0)
        self.capacity_bytes_per_s = baud / 10.0

    def write(self, data: bytes) -> bool:
        try:
            n = self.port.write(data)
            return n == len(data)
        except Exception:   # pyserial raises SerialTimeoutException / OSError when the buffer is full
            return False

    def busy(self) -> bool:
        """More than a frame still waiting: do not queue another (newest command only)."""
        try:
            return self.port.out_waiting > 64
        except OSError:
            return False

    def read(self, max_bytes: int) -> bytes:
        try:
            n = min(self.port.in_waiting, max_bytes)
            return self.port.read(n) if n else b""
        except OSError:
            return b""

    def fileno(self) -> int:
        return self.port.fileno()

    def close(self) -> None:
        self.port.close()


def open_transport(kind: str, *, udp_local: str = "", udp_remote: str = "", serial_device: str = "",
                   baud: int = 57600):
    if kind == "udp":
        host, port = udp_local.rsplit(":", 1)
        remote = None
        if udp_remote:
            rh, rp = udp_remote.rsplit(":", 1)
            remote = (rh, int(rp))
        return UdpTransport((host, int(port)), remote)
    if kind == "serial":
        return SerialTransport(serial_device, baud)
    raise ValueError(f"transport {kind!r}: must be udp or serial")


# --- statistics ---------------------------------------------------------------------------------------
@dataclass
class LinkStats:
    frames_sent: int = 0
    bytes_sent: int = 0
    frames_received: int = 0
    bytes_received: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    frame_bytes: dict[str, int] = field(default_factory=dict)   # size of the last frame sent, by message
    lost: int = 0                   # from sequence-number gaps of accepted frames
    dropped_busy: int = 0           # frames not sent because the link was still busy
    last_heartbeat_s: float = float("-inf")
    _seq: dict[tuple[int, int], int] = field(default_factory=dict)
    _window: list[tuple[float, int]] = field(default_factory=list)

    def sent(self, now_s: float, n: int) -> None:
        self.frames_sent += 1
        self.bytes_sent += n
        self._window.append((now_s, n))

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def received(self, msg, n: int) -> None:
        self.frames_received += 1
        self.bytes_received += n
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        last = self._seq.get(key)
        if last is not None:
            self.lost += (seq - last - 1) % 256
        self._seq[key] = seq

    def bytes_per_s(self, now_s: float, window_s: float = 1.0) -> float:
        self._window = [(t, n) for t, n in self._window if t > now_s - window_s]
        return sum(n for _, n in self._window) / window_s


class Endpoint:
    """One side of the link: a pymavlink encoder/parser on a transport, signing outgoing frames,
    verifying incoming ones (``require_signed``), with statistics."""

    def __init__(self, transport, system_id: int, component_id: int, key: bytes | None, link_id: int,
                 require_signed: bool):
        self.transport = transport
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key          # for signing outgoing frames only ...
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = mavlink_time_10us()
        self._parser = mavlink.MAVLink(None)           # ... incoming frames are parsed without a key
        self._parser.robust_parsing = True
        self.verifier = SignatureVerifier(key) if key is not None else None
        self.require_signed = require_signed
        self.stats = LinkStats()

    def encode(self, msg) -> bytes:
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, mavlink_time_10us())
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256     # pack() does not advance it (MAVLink.send does)
        return buf

    def send(self, msg, now_s: float, drop_if_busy: bool = False) -> bool:
        if drop_if_busy and self.transport.busy():
            self.stats.dropped_busy += 1
            return False
        buf = self.encode(msg)
        ok = self.transport.write(buf)
        if ok:
            self.stats.sent(now_s, len(buf))
            self.stats.frame_bytes[msg.get_type()] = len(buf)
        return ok

    def receive(self) -> list:
        """Accepted messages from what has arrived; rejected frames are counted by reason."""
        data = self.transport.read(MAX_READ_BYTES)
        if not data:
            return []
        out = []
        try:
            msgs = self._parser.parse_buffer(data) or []
        except mavlink.MAVError:
            msgs = []
            self.stats.reject("unparseable")
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats.reject("bad_data")
                continue
            buf = bytes(m.get_msgbuf())
            if self.verifier is not None:
                why = self.verifier.check(buf)
                if why is not None and (self.require_signed or why != "unsigned"):
                    self.stats.reject(why)
                    continue
            elif self.require_signed:
                self.stats.reject("unsigned")
                continue
            self.stats.received(m, len(buf))
            out.append(m)
        return out
