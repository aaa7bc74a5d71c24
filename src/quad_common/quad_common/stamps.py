"""builtin_interfaces Time/Duration <-> seconds, without ROS (anything with ``sec`` and ``nanosec``).

The nodes and the offline tools (bag replay through the controller) must turn a header stamp into
the same float bit for bit, so there is one definition."""
from __future__ import annotations


def stamp_to_s(stamp) -> float:
    """Time/Duration -> seconds."""
    return sec_ns_to_s(stamp.sec, stamp.nanosec)


def sec_ns_to_s(sec: int, nanosec: int) -> float:
    """(sec, nanosec) of a stamp as it comes off the wire (quad_common.cdr) -> seconds, as stamp_to_s."""
    return sec + nanosec * 1e-9


def s_to_sec_ns(t_s: float) -> tuple[int, int]:
    """Seconds -> (sec, nanosec), rounded to the nanosecond, as set_stamp."""
    return divmod(int(round(t_s * 1e9)), 1_000_000_000)


def set_stamp(stamp, t_s: float) -> None:
    """Seconds -> an existing Time/Duration field, rounded to the nanosecond."""
    stamp.sec, stamp.nanosec = s_to_sec_ns(t_s)


def stamp_to_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec
