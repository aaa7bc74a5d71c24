"""A bag of the suite as numpy arrays (what the plots and the summary use), from sim or real flights.

Every series is (t_s, values...) on the header stamps where the message has one (the clock the
controller used) and on the log time otherwise, in seconds after one instant, ``origin``: the one the
caller gives (``quadfly fly``: its arm request, so that the figures share the time base of its
summary), else the first arm request the controller accepted (its ``~/requests``, in the bag), else the
bag's first message.
Topics are found by shape: any ``/vrpn_mocap/<body>/pose``; ground truth ``/<sim>/odom`` when the
bag is from the simulator; the controller's and the bridge's topics by their names. Missing topics
give empty arrays (a real flight has no ground truth; a sim flight has no bridge).
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

import numpy as np

from quad_common.stamps import stamp_to_ns

from .bag_reader import Bag


def _arr(rows, width) -> np.ndarray:
    return np.array(rows, dtype=float).reshape(-1, width) if rows else np.zeros((0, width))


@dataclass
class FlightLog:
    bag: str
    duration_s: float
    rigid_body: str | None
    mocap: np.ndarray          # t, x, y, z, qw, qx, qy, qz      (world ENU / body FLU)
    odom: np.ndarray           # t, x, y, z, qw, qx, qy, qz      ground truth (sim only)
    ref: np.ndarray            # t, x, y, z                      controller reference (ENU)
    cmd: np.ndarray            # t, thrust [N], tx, ty, tz [N·m] (body FLU)
    sigma: np.ndarray          # t, x, y, z                      (paper body frame A)
    s_q: np.ndarray            # t, x, y, z
    q_err: np.ndarray          # t, w, x, y, z
    motors: np.ndarray         # t, thrust per motor [N]
    pulses: np.ndarray         # t, pulse per motor [µs]         (bridge, log time)
    link: np.ndarray           # t, bytes/s, utilisation, lost, heartbeat age [s], stale dropped
    states: list[tuple[float, str]] = field(default_factory=list)
    transitions: list[tuple[float, str]] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    origin: str = "the bag's first message"   # what t = 0 is
    start_s: float = 0.0                # the bag's first and last message on that time axis
    end_s: float | None = None

    def __post_init__(self) -> None:
        if self.end_s is None:
            self.end_s = self.start_s + self.duration_s

    @property
    def path(self) -> np.ndarray:
        """The vehicle's position: ground truth when there is one, else motion capture."""
        return self.odom if len(self.odom) else self.mocap

    def flying_windows(self) -> list[tuple[float, float]]:
        out, start = [], None
        for t, s in self.states:
            if s == "FLYING" and start is None:
                start = t
            elif s != "FLYING" and start is not None:
                out.append((start, t))
                start = None
        if start is not None:
            out.append((start, self.end_s))
        return out


def _num(kv: dict, key: str) -> float:
    try:
        return float(kv[key])
    except (KeyError, ValueError):
        return math.nan


def _first_arm_s(bag: Bag, topic: str) -> float | None:
    """``t`` [s] of the first accepted arm in the controller's request log (request_log.py)."""
    for _, _, m in bag.decoded([topic]):
        try:
            d = json.loads(m.data)
        except ValueError:
            continue
        if d.get("request") == "arm" and d.get("ok"):
            return float(d["t"])
    return None


def load(bag: Bag, origin_s: float | None = None, origin: str = "the arm request") -> FlightLog:
    """``origin_s``: t = 0 on the bag's clock [s] (named ``origin``); default: see the module."""
    t0 = bag.start_ns
    names = list(bag.topics)
    bodies = sorted({m.group(1) for t in names if (m := re.fullmatch(r"/vrpn_mocap/([^/]+)/pose", t))})
    rb = bodies[0] if bodies else None
    ctrl = next((t.rsplit("/", 1)[0] for t in names if t.endswith("/reference")), "/sosm_controller")
    if origin_s is None and f"{ctrl}/requests" in bag.topics:
        origin_s = _first_arm_s(bag, f"{ctrl}/requests")
        origin = "the controller's first accepted arm request"
    if origin_s is None:
        origin = "the bag's first message"
    else:
        t0 = round(origin_s * 1e9)
    warnings = []
    if len(bodies) > 1:
        warnings.append(f"several rigid bodies {bodies}: plotting {rb}")
    odom_topic = next((t for t in names if t.endswith("/odom") and bag.topics[t].msgtype == "nav_msgs/msg/Odometry"),
                      None)
    bridge = next((t.rsplit("/", 1)[0] for t in names if t.endswith("/pulses")), "/quad_bridge")
    want = {f"/vrpn_mocap/{rb}/pose": "mocap", odom_topic: "odom", f"{ctrl}/reference": "ref",
            "/command_wrench": "cmd", f"{ctrl}/sigma": "sigma", f"{ctrl}/s_q": "s_q",
            f"{ctrl}/attitude_error": "q_err", "/flight_state": "state", f"{ctrl}/transitions": "transitions",
            f"{bridge}/pulses": "pulses", "/diagnostics": "diag"}
    motors_topic = next((t for t in names if t.endswith("/motors") and
                         bag.topics[t].msgtype == "sensor_msgs/msg/JointState"), None)
    want[motors_topic] = "motors"
    want.pop(None, None)
    rows = {k: [] for k in ("mocap", "odom", "ref", "cmd", "sigma", "s_q", "q_err", "motors", "pulses", "link")}
    states, transitions = [], []

    def ts(msg, t_ns) -> float:
        ns = stamp_to_ns(msg.header.stamp)
        return ((ns if ns else t_ns) - t0) * 1e-9

    for topic, t_ns, m in bag.decoded([t for t in want if t in bag.topics]):
        kind = want[topic]
        tl = (t_ns - t0) * 1e-9
        if kind in ("mocap", "odom"):
            pose = m.pose if kind == "mocap" else m.pose.pose
            p, q = pose.position, pose.orientation
            rows[kind].append((ts(m, t_ns), p.x, p.y, p.z, q.w, q.x, q.y, q.z))
        elif kind == "ref":
            p = m.pose.position
            rows["ref"].append((ts(m, t_ns), p.x, p.y, p.z))
        elif kind == "cmd":
            w = m.wrench
            rows["cmd"].append((ts(m, t_ns), w.force.z, w.torque.x, w.torque.y, w.torque.z))
        elif kind in ("sigma", "s_q"):
            v = m.vector
            rows[kind].append((ts(m, t_ns), v.x, v.y, v.z))
        elif kind == "q_err":
            q = m.quaternion
            rows["q_err"].append((ts(m, t_ns), q.w, q.x, q.y, q.z))
        elif kind == "motors":
            rows["motors"].append((ts(m, t_ns), *m.effort))
        elif kind == "pulses":
            rows["pulses"].append((tl, *m.data))
        elif kind == "state":
            states.append((tl, m.data))
        elif kind == "transitions":
            transitions.append((tl, m.data))
        elif kind == "diag":
            for st in m.status:
                if st.name.startswith(bridge.strip("/")) or "link" in st.name:
                    kv = {x.key: x.value for x in st.values}
                    if "bytes_per_s" in kv:
                        rows["link"].append((tl, _num(kv, "bytes_per_s"), _num(kv, "utilisation"),
                                             _num(kv, "lost_from_vehicle"), _num(kv, "vehicle_heartbeat_age_s"),
                                             _num(kv, "stale_dropped")))
    widths = {"mocap": 8, "odom": 8, "ref": 4, "cmd": 5, "sigma": 4, "s_q": 4, "q_err": 5, "link": 6}
    nmot = max((len(r) for r in rows["motors"]), default=5)
    npul = max((len(r) for r in rows["pulses"]), default=5)
    widths.update(motors=nmot, pulses=npul)
    arrays = {k: _arr(v, widths[k]) for k, v in rows.items()}
    for k in ("mocap", "odom", "ref", "cmd", "sigma", "s_q", "q_err", "motors"):
        a = arrays[k]
        if len(a) > 1:
            arrays[k] = a[np.argsort(a[:, 0], kind="stable")]
    warnings.extend(bag.warnings)
    return FlightLog(str(bag.path), (bag.end_ns - bag.start_ns) * 1e-9, rb, states=states, transitions=transitions,
                     topics={t: m.count for t, m in bag.topics.items()}, warnings=warnings, origin=origin,
                     start_s=(bag.start_ns - t0) * 1e-9, **arrays)


def _interp(series: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, series[:, 0], series[:, i]) for i in range(1, 4)])


def mocap_gaps(dt_s: np.ndarray) -> tuple[float, np.ndarray]:
    """(nominal interval [s], which intervals are dropouts) of successive motion-capture stamps.

    vrpn_mocap stamps a pose with its 100 Hz poll instant, so a 75 Hz stream has intervals of 10 and
    20 ms (13.3 ms on average) and a 240 Hz one bursts µs apart every 10 ms: the median is no nominal
    interval and 1.5 times it no gap threshold. The nominal interval is the mean interval; a dropout is
    an interval longer than 1.5 of it, and longer than it plus the spread the quantisation gives (5th to
    95th percentile of the intervals); the mean is then taken again without the dropouts. A single lost
    sample that the quantisation hides (75 Hz: 20 ms either way) is not seen, here or anywhere else."""
    spread = float(np.percentile(dt_s, 95) - np.percentile(dt_s, 5))
    nominal = float(np.mean(dt_s))
    for _ in range(2):
        is_gap = dt_s > max(1.5 * nominal, nominal + spread) + 1e-6
        nominal = float(np.mean(dt_s[~is_gap])) if not is_gap.all() else nominal
    return nominal, is_gap


def metrics(log: FlightLog) -> dict:
    """Tracking (while FLYING), motion-capture rate and dropouts, commands, link."""
    out: dict = {"bag": log.bag, "duration_s": log.duration_s, "rigid_body": log.rigid_body,
                 "position_source": "ground truth" if len(log.odom) else "motion capture"}
    path, ref = log.path, log.ref
    if len(path) > 1 and len(ref):
        mask = np.zeros(len(ref), bool)
        for a, b in log.flying_windows() or [(0.0, math.inf)]:
            mask |= (ref[:, 0] >= a) & (ref[:, 0] <= b)
        r = ref[mask]
        if len(r):
            e = _interp(path, r[:, 0]) - r[:, 1:4]
            n = np.linalg.norm(e, axis=1)
            out["tracking"] = {"samples": int(len(r)), "rms_m": float(np.sqrt(np.mean(n ** 2))),
                               "max_m": float(n.max()),
                               "rms_axis_m": [float(np.sqrt(np.mean(e[:, i] ** 2))) for i in range(3)]}
    if len(log.mocap) > 2:
        dt = np.diff(log.mocap[:, 0])
        nominal, is_gap = mocap_gaps(dt)
        gaps = dt[is_gap]
        span = log.mocap[-1, 0] - log.mocap[0, 0]
        out["mocap"] = {"samples": int(len(log.mocap)), "rate_hz": (len(log.mocap) - 1) / span if span > 0 else math.nan,
                        "dropouts": int(len(gaps)), "max_gap_s": float(dt.max()),
                        "missing_samples": int(np.sum(np.round(gaps / nominal) - 1)) if nominal > 0 else 0}
    if len(log.cmd):
        out["commands"] = {"count": int(len(log.cmd)), "thrust_min_n": float(log.cmd[:, 1].min()),
                           "thrust_max_n": float(log.cmd[:, 1].max()),
                           "torque_max_abs_nm": [float(np.abs(log.cmd[:, i]).max()) for i in (2, 3, 4)]}
    if len(log.link):
        last = log.link[-1]
        out["link"] = {"bytes_per_s": float(np.nanmedian(log.link[:, 1])),
                       "utilisation_max": float(np.nanmax(log.link[:, 2])), "lost_from_vehicle": float(last[3]),
                       "heartbeat_age_max_s": float(np.nanmax(log.link[:, 4])), "stale_dropped": float(last[5])}
    out["states"] = [s for _, s in log.states]
    return out


def summary_markdown(m: dict, figures: list[str]) -> str:
    lines = [f"# Flight summary: `{m['bag']}`", "", f"- duration {m['duration_s']:.1f} s, rigid body "
             f"`{m['rigid_body']}`, position from {m['position_source']}"]
    if m.get("states"):
        lines.append(f"- flight states: {' → '.join(m['states'])}")
    if "tracking" in m:
        t = m["tracking"]
        lines.append(f"- tracking while FLYING: RMS {t['rms_m'] * 100:.2f} cm, max {t['max_m'] * 100:.2f} cm "
                     f"(x/y/z RMS {', '.join(f'{v * 100:.2f}' for v in t['rms_axis_m'])} cm; {t['samples']} samples)")
    if "mocap" in m:
        c = m["mocap"]
        lines.append(f"- motion capture: {c['samples']} samples at {c['rate_hz']:.1f} Hz, {c['dropouts']} dropouts "
                     f"({c['missing_samples']} samples missing), longest gap {c['max_gap_s'] * 1000:.0f} ms")
    if "commands" in m:
        c = m["commands"]
        lines.append(f"- commands: {c['count']}, thrust {c['thrust_min_n']:.2f}…{c['thrust_max_n']:.2f} N, "
                     f"|τ| max {', '.join(f'{v:.3f}' for v in c['torque_max_abs_nm'])} N·m")
    if "link" in m:
        c = m["link"]
        lines.append(f"- link: {c['bytes_per_s']:.0f} B/s, utilisation max {c['utilisation_max'] * 100:.1f} %, "
                     f"{c['lost_from_vehicle']:.0f} frames lost from the vehicle, heartbeat age max "
                     f"{c['heartbeat_age_max_s']:.2f} s")
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in figures), ""]
    return "\n".join(lines)


def from_mission_record(rec: dict, origin_s: float | None = None) -> FlightLog:
    """What ``quadfly fly``'s mission client saw (when no bag was recorded), as a FlightLog; t = 0 at
    ``origin_s`` (its arm request), else at the first sample."""
    odom, ref, cmd = _arr(rec.get("odom"), 8), _arr(rec.get("ref"), 4), _arr(rec.get("cmd"), 5)
    mot = rec.get("motors") or []
    motors = _arr(mot, max((len(r) for r in mot), default=5))
    first = min((a[0, 0] for a in (odom, ref, cmd, motors) if len(a)), default=0.0)
    last = max((a[-1, 0] for a in (odom, ref, cmd) if len(a)), default=first)
    t0 = first if origin_s is None else origin_s
    for a in (odom, ref, cmd, motors):
        if len(a):
            a[:, 0] -= t0
    empty = {k: _arr([], w) for k, w in (("mocap", 8), ("sigma", 4), ("s_q", 4), ("q_err", 5), ("pulses", 5),
                                         ("link", 6))}
    return FlightLog("(mission client)", last - first, None, odom=odom, ref=ref, cmd=cmd, motors=motors,
                     states=[(t - t0, s) for t, s in rec.get("state", [])],
                     origin="the first sample" if origin_s is None else "the arm request", start_s=first - t0,
                     **empty)
