"""The control loop's messages as CDR bytes, without rclpy's message classes (pure: no ROS import).

Why: rclpy converts every message it takes into Python objects of the generated classes, and every message
it publishes back, field by field. On this host a cold ``take`` of a ``PoseStamped`` (the controller wakes
every 13 ms, its caches cold) measured 225 us of the 1.06 ms between a pose's receipt and its command, and
publishing a ``WrenchStamped`` ~200 us (docs/benchmarks.md, "Where the node path's time goes"). rclpy takes
and publishes the serialized bytes as they are (``create_subscription(..., raw=True)``; ``publish(bytes)``):
the nodes decode and encode the few message types of the loop here, with ``struct``: the stamped
float64 messages of the loop, ``Clock``, and the ground truth (``nav_msgs/Odometry``, ``sensor_msgs/JointState``)
that the simulator publishes and the mission client takes at 100 Hz (their covariance arrays alone made
rclpy's conversion of an ``Odometry`` most of that client's CPU, docs/benchmarks.md).

The wire format is what rmw_fastrtps writes for ROS 2 types: a 4-byte encapsulation header (representation
identifier ``00 01`` little-endian CDR, ``00 00`` big-endian, options ``00 00``), then the fields in IDL
order, each primitive aligned to its size counted from the end of that header (OMG CDR / XCDR1); a string
is a uint32 length counting its terminating NUL, the bytes, the NUL; a sequence is a uint32 count, then
its elements, each aligned as it would be alone (an empty sequence of float64 has no padding). ``std_msgs/Header``
is ``int32 sec, uint32 nanosec, string frame_id``. Decoding accepts both byte orders (a writer's choice);
encoding writes little-endian, as rmw_fastrtps does on every host ROS 2 runs on.

Anything else (another representation, a truncated buffer, a string without its NUL, a length past the
end, a frame id that is not UTF-8) raises ``CdrError``: the nodes reject such a message at the boundary
and count it. Tested against rclpy's own serializer and against rosbags' (test_cdr.py).
"""
from __future__ import annotations

import struct

LE_ID = b"\x00\x01\x00\x00"       # CDR_LE, options 0: what rmw_fastrtps writes
BE_ID = b"\x00\x00\x00\x00"       # CDR_BE
_U32 = {"<": struct.Struct("<I"), ">": struct.Struct(">I")}
_STAMP = {"<": struct.Struct("<iI"), ">": struct.Struct(">iI")}
MAX_STRING = 4096                 # a frame id longer than this is not a frame id
MAX_SEQUENCE = 4096               # nor a JointState of more joints than this


class CdrError(ValueError):
    """A buffer that is not the message it was taken as."""


def _order(buf: bytes) -> str:
    rid = buf[:2]
    if rid == b"\x00\x01":
        return "<"
    if rid == b"\x00\x00":
        return ">"
    raise CdrError(f"representation identifier {rid.hex() or 'missing'}: expected 0001 (CDR LE) or 0000 (CDR BE)")


def _string(buf: bytes, e: str, off: int) -> tuple[str, int]:
    """A CDR string at payload-relative alignment: (text, offset after it)."""
    off += -(off - 4) % 4
    if off + 4 > len(buf):
        raise CdrError(f"string length at byte {off}: the buffer ends at {len(buf)}")
    (n,) = _U32[e].unpack_from(buf, off)
    off += 4
    if n == 0 or n > MAX_STRING or off + n > len(buf):
        raise CdrError(f"string of length {n} at byte {off}: the buffer ends at {len(buf)}")
    if buf[off + n - 1] != 0:
        raise CdrError(f"string at byte {off} has no terminating NUL")
    try:
        text = buf[off:off + n - 1].decode("utf-8")
    except UnicodeDecodeError as err:
        raise CdrError(f"string at byte {off} is not UTF-8: {err}") from None
    return text, off + n


def _doubles(buf: bytes, e: str, off: int, n: int) -> tuple[tuple, int]:
    """``n`` float64 from ``off`` (aligned first): (values, offset after them)."""
    if n:
        off += -(off - 4) % 8
    end = off + 8 * n
    if end > len(buf):
        raise CdrError(f"{n} float64 from byte {off}: the buffer ends at {len(buf)}")
    return struct.unpack_from(f"{e}{n}d", buf, off), end


def _count(buf: bytes, e: str, off: int, what: str) -> tuple[int, int]:
    """A sequence's uint32 count: (count, offset after it)."""
    off += -(off - 4) % 4
    if off + 4 > len(buf):
        raise CdrError(f"count of {what} at byte {off}: the buffer ends at {len(buf)}")
    (n,) = _U32[e].unpack_from(buf, off)
    if n > MAX_SEQUENCE:
        raise CdrError(f"{n} {what} at byte {off}: more than {MAX_SEQUENCE}")
    return n, off + 4


def _header(buf: bytes) -> tuple[str, int, int, str, int]:
    """(byte order, sec, nanosec, frame_id, offset after the header)."""
    if len(buf) < 16:
        raise CdrError(f"{len(buf)} bytes: shorter than a header")
    e = _order(buf)
    sec, nanosec = _STAMP[e].unpack_from(buf, 4)
    frame_id, off = _string(buf, e, 12)
    return e, sec, nanosec, frame_id, off


def _stamped(buf: bytes, n_doubles: int) -> tuple[int, int, str, tuple]:
    """Header, then ``n_doubles`` float64: (sec, nanosec, frame_id, doubles)."""
    e, sec, nanosec, frame_id, off = _header(buf)
    return sec, nanosec, frame_id, _doubles(buf, e, off, n_doubles)[0]


def decode_pose_stamped(buf: bytes) -> tuple[int, int, str, tuple[float, float, float], tuple[float, float, float, float]]:
    """geometry_msgs/PoseStamped -> (sec, nanosec, frame_id, position xyz, orientation xyzw as on the wire)."""
    sec, nanosec, frame_id, d = _stamped(buf, 7)
    return sec, nanosec, frame_id, d[0:3], d[3:7]


def decode_twist_stamped(buf: bytes) -> tuple[int, int, str, tuple[float, float, float], tuple[float, float, float]]:
    """geometry_msgs/TwistStamped -> (sec, nanosec, frame_id, linear xyz, angular xyz)."""
    sec, nanosec, frame_id, d = _stamped(buf, 6)
    return sec, nanosec, frame_id, d[0:3], d[3:6]


def decode_wrench_stamped(buf: bytes) -> tuple[int, int, str, tuple[float, float, float], tuple[float, float, float]]:
    """geometry_msgs/WrenchStamped -> (sec, nanosec, frame_id, force xyz, torque xyz)."""
    sec, nanosec, frame_id, d = _stamped(buf, 6)
    return sec, nanosec, frame_id, d[0:3], d[3:6]


def decode_odometry(buf: bytes) -> tuple[int, int, str, str, tuple, tuple, tuple, tuple]:
    """nav_msgs/Odometry -> (sec, nanosec, frame_id, child_frame_id, position xyz, orientation xyzw as on the
    wire, linear xyz, angular xyz); the covariances are skipped (checked to be there)."""
    e, sec, nanosec, frame_id, off = _header(buf)
    child, off = _string(buf, e, off)
    d, _ = _doubles(buf, e, off, 7 + 36 + 6 + 36)
    return sec, nanosec, frame_id, child, d[0:3], d[3:7], d[43:46], d[46:49]


def decode_joint_state(buf: bytes) -> tuple[int, int, str, tuple[str, ...], tuple, tuple, tuple]:
    """sensor_msgs/JointState -> (sec, nanosec, frame_id, names, position, velocity, effort)."""
    e, sec, nanosec, frame_id, off = _header(buf)
    n, off = _count(buf, e, off, "names")
    names = []
    for _ in range(n):
        name, off = _string(buf, e, off)
        names.append(name)
    arrays = []
    for what in ("positions", "velocities", "efforts"):
        k, off = _count(buf, e, off, what)
        a, off = _doubles(buf, e, off, k)
        arrays.append(a)
    return sec, nanosec, frame_id, tuple(names), *arrays


def header_prefix(sec: int, nanosec: int, frame_id: str) -> bytes:
    """Encapsulation + std_msgs/Header, padded so that a float64 may follow (payload-relative 8)."""
    return _pad8(_unpadded_header(sec, nanosec, frame_id))


_D = {n: struct.Struct(f"<{n}d") for n in (3, 4, 6, 7)}


def encode_stamped(sec: int, nanosec: int, frame_id: str, values) -> bytes:
    """A header and float64 fields: PoseStamped (position xyz, orientation xyzw), TwistStamped / WrenchStamped
    (6), Vector3Stamped (3), QuaternionStamped (xyzw), PointStamped (3)."""
    return header_prefix(sec, nanosec, frame_id) + _D[len(values)].pack(*values)


def encode_stamped_prefixed(prefix: bytes, values) -> bytes:
    """As ``encode_stamped`` with the header already built by ``header_prefix`` (a constant frame id, a stamp
    patched in by ``with_stamp``)."""
    return prefix + _D[len(values)].pack(*values)


def with_stamp(prefix: bytes, sec: int, nanosec: int) -> bytes:
    """``prefix`` (from ``header_prefix``) with another stamp."""
    return prefix[:4] + _STAMP["<"].pack(sec, nanosec) + prefix[12:]


def encode_clock(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock."""
    return LE_ID + _STAMP["<"].pack(sec, nanosec)


_ZERO36 = b"\0" * (8 * 36)


def encode_odometry(prefix: bytes, pos, quat_xyzw, linear, angular) -> bytes:
    """nav_msgs/Odometry with zero covariances; ``prefix`` from ``odometry_prefix`` (``with_stamp`` patches it)."""
    return prefix + _D[7].pack(*pos, *quat_xyzw) + _ZERO36 + _D[6].pack(*linear, *angular) + _ZERO36


def odometry_prefix(sec: int, nanosec: int, frame_id: str, child_frame_id: str) -> bytes:
    """Encapsulation, header and child_frame_id of an Odometry, padded so that its pose may follow."""
    head = _unpadded_header(sec, nanosec, frame_id)
    return _pad8(head + _string_bytes(head, child_frame_id))


def encode_joint_state(sec: int, nanosec: int, frame_id: str, names, position, velocity, effort) -> bytes:
    """sensor_msgs/JointState."""
    out = _unpadded_header(sec, nanosec, frame_id)
    out += _u32_bytes(out, len(names))
    for n in names:
        out += _string_bytes(out, n)
    for a in (position, velocity, effort):
        out += _u32_bytes(out, len(a))
        if a:
            out += _pad(out, 8) + struct.pack(f"<{len(a)}d", *a)
    return out


def _pad(buf: bytes, align: int) -> bytes:
    return b"\0" * (-(len(buf) - 4) % align)


def _pad8(buf: bytes) -> bytes:
    return buf + _pad(buf, 8)


def _u32_bytes(before: bytes, n: int) -> bytes:
    """A uint32 (a string's length, a sequence's count) that follows ``before``: its padding and value."""
    return _pad(before, 4) + _U32["<"].pack(n)


def _string_bytes(before: bytes, text: str) -> bytes:
    """A CDR string that follows ``before``: its padding, length, bytes and NUL."""
    f = text.encode("utf-8") + b"\0"
    return _u32_bytes(before, len(f)) + f


def _unpadded_header(sec: int, nanosec: int, frame_id: str) -> bytes:
    head = LE_ID + _STAMP["<"].pack(sec, nanosec)
    return head + _string_bytes(head, frame_id)
