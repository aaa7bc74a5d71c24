"""The controller's request log (topic ``~/requests``): every input that is not motion capture, with
the moment it was applied, so that a recorded flight can be replayed through the controller core
exactly (``quadfly bag rerun``).

One JSON object per message (floats written with ``repr`` precision, so they round-trip exactly):

    {"t": now_s, "after": stamp_s | null, "request": name, "ok": bool, "message": str,
     "msg_stamp_ns": int | null, "seq": int | null, "rx_ns": int | null}

``t`` is the node's clock when the request was applied, ``after`` the stamp of the last motion-capture
sample the controller had accepted at that moment (the request took effect between that sample's
command and the next one), ``msg_stamp_ns`` the header stamp of the command_pose/command_trajectory
message the request came from (how the replay finds that message in the bag), ``seq`` the number of
input-log events (input_log.py) the controller had handled before it and ``rx_ns`` its receive clock
(the mocap age of arm and take-off is judged on it): with them the replay places and answers it
exactly. Records without them (older bags) are placed by ``after``.
Requests: arm, disarm, takeoff, land, emergency_stop, start_trajectory, command_pose, command_trajectory.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

REQUESTS = ("arm", "disarm", "takeoff", "land", "emergency_stop", "start_trajectory", "command_pose",
            "command_trajectory")


@dataclass(frozen=True, slots=True)
class Request:
    t_s: float
    after_s: float | None
    name: str
    ok: bool
    message: str
    msg_stamp_ns: int | None = None
    seq: int | None = None
    rx_ns: int | None = None

    def to_json(self) -> str:
        return json.dumps({"t": self.t_s, "after": self.after_s, "request": self.name, "ok": self.ok,
                           "message": self.message, "msg_stamp_ns": self.msg_stamp_ns, "seq": self.seq,
                           "rx_ns": self.rx_ns})

    @property
    def rx_s(self) -> float:
        """The receive clock when it was applied (older records: its ROS clock time)."""
        return self.t_s if self.rx_ns is None else self.rx_ns * 1e-9

    @classmethod
    def from_json(cls, text: str) -> "Request":
        """Raises ValueError naming what is wrong."""
        try:
            d = json.loads(text)
            r = cls(float(d["t"]), None if d["after"] is None else float(d["after"]), str(d["request"]),
                    bool(d["ok"]), str(d["message"]),
                    None if d.get("msg_stamp_ns") is None else int(d["msg_stamp_ns"]),
                    None if d.get("seq") is None else int(d["seq"]), None if d.get("rx_ns") is None else int(d["rx_ns"]))
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"not a request record ({e}): {text[:80]!r}") from None
        if r.name not in REQUESTS:
            raise ValueError(f"unknown request {r.name!r}")
        return r
