"""builtin_interfaces Time/Duration <-> seconds, without ROS (anything with ``sec`` and ``nanosec``).

The nodes and the offline tools (bag replay through the controller) must turn a header stamp into
the same float bit for bit, so there is one definition."""
from __future__ import annotations


def stamp_to_s(stamp) -> float:
    """Time/Duration -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def set_stamp(stamp, t_s: float) -> None:
    """Seconds -> an existing Time/Duration field, rounded to the nanosecond."""
    stamp.sec, stamp.nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)


def stamp_to_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec
