"""Replay a recorded flight through the controller core (``FlightCore``), offline, with a given
parameter set, and compare what it commands with what was recorded.

Inputs taken from the bag: the motion capture (``/vrpn_mocap/<rigid_body>/pose`` and ``/twist``), the
controller's input log (``/<controller>/input_log``: the order in which it handled poses, twists and
watchdog ticks, with the receive clock and the ROS clock of each, see ``quad_sosm_control.input_log``),
its request log (``/<controller>/requests``: arm, take-off, setpoints, ... with the moment each was
applied and the number of inputs handled before it, see ``quad_sosm_control.request_log``) and the
``command_pose``/``command_trajectory`` messages it refers to, and the bridge's ``/vehicle_state``
(arming interlocks, the kill), each applied at its own stamp (the bridge's clock): before the first input
or request the controller handled later on its ROS clock (a take-off that waited for the stage's
acknowledgement must see it).

Order: as the input log says; each sample found in the bag by its topic and stamp, handled with the
logged times; each request before the input it preceded. With the flight's parameters every command is
reproduced bit for bit, whatever the clocks did (a mocap PC's clock, a controller starved under load,
samples that never reached the controller: they are in the bag but not in the log, and are counted as
``inputs_unused``). A sample the controller handled but the recorder lost (``inputs_missing``) makes an
exact replay impossible: said so. With other parameters the report says what would have been commanded
instead, open loop (the vehicle's recorded motion does not react to the replayed commands).

Bags without an input log (an older controller), and the tail the log's last batch did not reach:
derived. Samples in stamp order (pose before twist), each handled at receive time = ROS clock = its
stamp; each request right after the sample it names as ``after``; watchdog ticks at the stamps of the
commands no sample explains. Exact only if the controller received each sample at its stamp (a
lockstep simulation roughly does; the log time is no substitute: a recorder busy with a backlog logs a
sample well after the controller used it).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from quad_common.stamps import stamp_to_ns, stamp_to_s
from quad_sosm_control import input_log
from quad_sosm_control.flight_core import Command, ControllerParams, FlightCore
from quad_sosm_control.mocap_input import PoseIn, TwistIn
from quad_sosm_control.request_log import Request
from quad_sosm_control.safety import VehicleState

from .bag_format import BagError
from .bag_reader import Bag

WRENCH_FIELDS = ("thrust_n", "torque_x_nm", "torque_y_nm", "torque_z_nm")
SIGNALS = ("sigma", "s_q", "tau_a", "tau_p")          # controller ~/<name>, Vector3Stamped, frame A


@dataclass
class FieldDiff:
    n: int = 0
    max_abs: float = 0.0
    sum_sq: float = 0.0
    first_divergence_s: float | None = None          # stamp [s] of the first |difference| > tolerance

    def add(self, t_s: float, d: float, tol: float) -> None:
        self.n += 1
        a = abs(d) if math.isfinite(d) else math.inf
        self.max_abs = max(self.max_abs, a)
        self.sum_sq += a * a
        if a > tol and self.first_divergence_s is None:
            self.first_divergence_s = t_s

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_sq / self.n) if self.n else 0.0


@dataclass
class RerunReport:
    bag: str
    tolerance: float
    t0_s: float
    fields: dict[str, FieldDiff] = field(default_factory=dict)     # "topic field" -> diff
    commands_recorded: int = 0
    commands_replayed: int = 0
    only_recorded: int = 0             # recorded commands the replay did not produce
    only_replayed: int = 0
    requests: int = 0
    requests_unplaced: int = 0
    outside_window: int = 0            # replayed commands outside the recorded commands' time span
    requests_changed: list[str] = field(default_factory=list)    # a request answered differently
    input_log: bool = False            # replayed in the order and at the receive times the controller logged
    inputs_missing: int = 0            # logged poses/twists the bag does not hold
    inputs_unused: int = 0             # poses/twists in the bag the controller never handled
    inputs_before_recording: int = 0   # logged poses/twists stamped before the first of their topic in the bag
    states_recorded: list[str] = field(default_factory=list)
    states_replayed: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return (self.only_recorded == 0 and self.only_replayed == 0 and not self.requests_changed
                and self.inputs_missing == 0
                and self.states_recorded == self.states_replayed
                and all(f.max_abs <= self.tolerance for f in self.fields.values()))

    def as_dict(self) -> dict:
        return {"bag": self.bag, "identical": self.identical, "tolerance": self.tolerance,
                "commands_recorded": self.commands_recorded, "commands_replayed": self.commands_replayed,
                "only_recorded": self.only_recorded, "only_replayed": self.only_replayed,
                "outside_window": self.outside_window, "input_log": self.input_log,
                "inputs_missing": self.inputs_missing, "inputs_unused": self.inputs_unused,
                "inputs_before_recording": self.inputs_before_recording,
                "requests": self.requests, "requests_unplaced": self.requests_unplaced,
                "requests_changed": self.requests_changed,
                "states_recorded": self.states_recorded, "states_replayed": self.states_replayed,
                "fields": {k: {"n": f.n, "max_abs": f.max_abs, "rms": f.rms,
                               "first_divergence_s": None if f.first_divergence_s is None
                               else f.first_divergence_s - self.t0_s} for k, f in self.fields.items()},
                "warnings": self.warnings}

    def markdown(self) -> str:
        verdict = "**identical**" if self.identical else "**differs**"
        lines = [f"# Replay of `{self.bag}` through the controller core: {verdict}", "",
                 f"commands recorded {self.commands_recorded}, replayed {self.commands_replayed} "
                 f"(only recorded {self.only_recorded}, only replayed {self.only_replayed}); "
                 f"requests {self.requests} ({self.requests_unplaced} placed by time); "
                 + (f"in the controller's order and receive times (input log; {self.inputs_missing} handled "
                    f"samples missing from the bag, {self.inputs_before_recording} handled before it started, "
                    f"{self.inputs_unused} in the bag never handled)"
                    if self.input_log else "receive times derived from the stamps (no input log)"), "",
                 "| topic field | n | max abs diff | RMS diff | first divergence [s after start] |",
                 "|---|---:|---:|---:|---:|"]
        for k, f in self.fields.items():
            fd = "—" if f.first_divergence_s is None else f"{f.first_divergence_s - self.t0_s:.3f}"
            lines.append(f"| {k} | {f.n} | {f.max_abs:.3e} | {f.rms:.3e} | {fd} |")
        if self.states_recorded != self.states_replayed:
            lines += ["", f"flight states recorded: {' → '.join(self.states_recorded)}",
                      f"flight states replayed: {' → '.join(self.states_replayed)}"]
        for r in self.requests_changed:
            lines.append(f"- request answered differently: {r}")
        for w in self.warnings:
            lines.append(f"- warning: {w}")
        return "\n".join(lines) + "\n"


def _dedupe(states: list[str]) -> list[str]:
    out = []
    for s in states:
        if not out or out[-1] != s:
            out.append(s)
    return out


def rerun(bag: Bag, params: ControllerParams, controller_node: str = "sosm_controller",
          tolerance: float = 0.0, progress=None) -> RerunReport:
    rb = params.rigid_body
    t_pose, t_twist = f"/vrpn_mocap/{rb}/pose", f"/vrpn_mocap/{rb}/twist"
    t_req, t_cmd = f"/{controller_node}/requests", "/command_wrench"
    t_log = f"/{controller_node}/input_log"
    t_sig = {s: f"/{controller_node}/{s}" for s in SIGNALS}
    uses_twist = params.input.velocity_source == "twist" or (params.input.velocity_source == "auto"
                                                              and t_twist in bag.topics)
    needed = [t_pose, t_cmd] + ([t_twist] if uses_twist else [])
    missing = [t for t in needed if t not in bag.topics]
    if missing:
        raise BagError(f"{bag.path}: cannot replay through the controller: topics {missing} are not in the bag")
    rep = RerunReport(str(bag.path), tolerance, bag.start_ns * 1e-9)
    if t_req not in bag.topics:
        rep.warnings.append(f"{t_req} not recorded: no arming or take-off to replay (a bag of an older controller?)")

    # --- read ----------------------------------------------------------------------------------
    mocap: list[tuple[int, int, str, object]] = []   # (stamp ns, 0 pose / 1 twist, topic, msg)
    recorded: dict[int, tuple[float, ...]] = {}     # command stamp ns -> (thrust, tx, ty, tz)
    signals: dict[str, dict[int, tuple[float, float, float]]] = {s: {} for s in SIGNALS}
    requests: list[Request] = []
    setpoint_msgs: dict[tuple[str, int], object] = {}
    log_batches: list = []
    vehicle_states: list[VehicleState] = []
    topics = [t for t in [t_pose, t_twist, t_req, t_log, t_cmd, "/command_pose", "/command_trajectory",
                          "/flight_state", "/vehicle_state", *t_sig.values()] if t in bag.topics]
    for topic, t_ns, msg in bag.decoded(topics):
        if topic in (t_pose, t_twist):
            mocap.append((stamp_to_ns(msg.header.stamp), 0 if topic == t_pose else 1, topic, msg))
        elif topic == t_cmd:
            w = msg.wrench
            recorded[stamp_to_ns(msg.header.stamp)] = (w.force.z, w.torque.x, w.torque.y, w.torque.z)
        elif topic == t_req:
            try:
                requests.append(Request.from_json(msg.data))
            except ValueError as e:
                rep.warnings.append(f"{t_req}: {e}")
        elif topic == t_log:
            try:
                log_batches.append(input_log.decode(msg.data))
            except ValueError as e:
                rep.warnings.append(f"{t_log}: {e}")
        elif topic in ("/command_pose", "/command_trajectory"):
            setpoint_msgs[(topic[1:], stamp_to_ns(msg.header.stamp))] = msg
        elif topic == "/flight_state":
            rep.states_recorded.append(msg.data)
        elif topic == "/vehicle_state":
            try:
                vehicle_states.append(VehicleState.from_json(msg.data))
            except ValueError as e:
                rep.warnings.append(f"/vehicle_state: {e}")
        else:
            name = topic.rsplit("/", 1)[1]
            v = msg.vector
            signals[name][stamp_to_ns(msg.header.stamp)] = (v.x, v.y, v.z)
    rep.warnings.extend(bag.warnings)
    mocap.sort(key=lambda e: (e[0], e[1]))
    if mocap:       # commands from before the recorder had all of the motion capture cannot be replayed
        kinds = {0} | ({1} if uses_twist else set())
        seen: dict[int, set] = {}
        for ns, k, _, _ in mocap:
            seen.setdefault(ns, set()).add(k)
        first = min((ns for ns, ks in seen.items() if ks >= kinds), default=mocap[0][0])
        early = [ns for ns in recorded if ns < first]
        for ns in early:
            del recorded[ns]
        if early:
            rep.warnings.append(f"{len(early)} commands stamped before the first complete motion-capture sample "
                                f"in the bag: not compared")
    rep.commands_recorded = len(recorded)
    rep.requests = len(requests)

    mocap_stamps = {e[0] for e in mocap}
    estops = {int(round(r.t_s * 1e9)) for r in requests if r.name == "emergency_stop" and r.rx_ns is None}
    ticks = sorted(ns for ns in recorded if ns not in mocap_stamps and ns not in estops)
    log_events, why = input_log.assemble(log_batches)
    rep.input_log = bool(log_events) and why is None
    if why is not None:
        rep.warnings.append(f"{t_log}: {why}: the replay derives receive times from the stamps")
        log_events = []
    elif not log_events:
        rep.warnings.append(f"{t_log} not recorded (a bag of an older controller?): the replay derives receive "
                            "times from the stamps, exact only if the controller received each sample at its stamp")

    # --- replay --------------------------------------------------------------------------------
    core = FlightCore(params)
    replayed: dict[int, tuple[float, ...]] = {}
    replayed_sig: dict[str, dict[int, tuple[float, float, float]]] = {s: {} for s in SIGNALS}
    states = [core.state.value]
    stamp_ns_of: dict[float, int] = {}

    def emit(cmd: Command | None) -> None:
        if cmd is None:
            return
        ns = stamp_ns_of.get(cmd.stamp_s, int(round(cmd.stamp_s * 1e9)))
        replayed[ns] = (float(cmd.thrust_n), *(float(v) for v in cmd.torque_flu))
        if cmd.output is not None:
            o = cmd.output
            for s, v in (("sigma", o.sigma), ("s_q", o.s_q), ("tau_a", o.tau_a), ("tau_p", o.tau_p)):
                replayed_sig[s][ns] = tuple(v)

    def note_state() -> None:
        if core.state.value != states[-1]:
            states.append(core.state.value)

    vs_next = 0

    def vehicle_until(t: float) -> None:
        nonlocal vs_next
        while vs_next < len(vehicle_states) and vehicle_states[vs_next].stamp_s <= t:
            v = vehicle_states[vs_next]
            vs_next += 1
            emit(core.on_vehicle_state(v, v.stamp_s))
            note_state()

    def apply(r: Request) -> None:
        vehicle_until(r.t_s)
        name = r.name
        if name == "emergency_stop":
            (ok, msg), cmd = core.emergency_stop(r.t_s, r.rx_s)
            emit(cmd)
        elif name in ("command_pose", "command_trajectory"):
            m = setpoint_msgs.get((name, r.msg_stamp_ns))
            if m is None:
                rep.warnings.append(f"{name} at t={r.t_s:.3f}: its message is not in the bag")
                return
            if name == "command_pose":
                p = m.pose.position
                ok, msg = core.command_pose(m.header.frame_id, (p.x, p.y, p.z), r.t_s)
            else:
                ok, msg = core.command_trajectory(m, r.t_s)
        elif name in ("arm", "takeoff", "preflight_passed"):
            ok, msg = {"arm": core.arm, "takeoff": core.takeoff,
                       "preflight_passed": core.acknowledge_preflight}[name](r.t_s, r.rx_s)
        else:
            fn = {"disarm": core.disarm, "land": core.land, "start_trajectory": core.start_builtin}[name]
            ok, msg = fn(r.t_s)
        if ok != r.ok:
            rep.requests_changed.append(f"{name} at t={r.t_s - rep.t0_s:.3f} s: recorded "
                                        f"{'ok' if r.ok else 'refused'} ({r.message}), replayed "
                                        f"{'ok' if ok else 'refused'} ({msg})")
        note_state()

    def feed(topic: str, m, rx_s: float, now_s: float, superseded: bool = False) -> None:
        s = stamp_to_s(m.header.stamp)
        stamp_ns_of[s] = stamp_to_ns(m.header.stamp)
        if topic == t_pose:
            p, o = m.pose.position, m.pose.orientation
            emit(core.on_pose(PoseIn(s, m.header.frame_id, (p.x, p.y, p.z), (o.w, o.x, o.y, o.z)), rx_s, now_s, superseded))
        else:
            v, w = m.twist.linear, m.twist.angular
            emit(core.on_twist(TwistIn(s, m.header.frame_id, (v.x, v.y, v.z), (w.x, w.y, w.z)), rx_s, now_s, superseded))
        note_state()

    # 1. Exact, from the controller's input log: its order, its receive and ROS clock times, its ticks;
    # requests after the number of events the controller had handled.
    n_logged = 0
    logged_upto_ns = -1            # the newest stamp of a logged pose or twist
    if log_events:
        by_key: dict[tuple[int, int], deque] = {}
        first_in_bag_ns: dict[int, int] = {}        # per topic: the recorder joins each when it sees it
        for e in mocap:
            first_in_bag_ns.setdefault(e[1], e[0])
        for e in mocap:
            by_key.setdefault((e[1], e[0]), deque()).append(e)
        by_seq: dict[int, list[Request]] = {}
        for r in requests:
            if r.seq is not None and r.seq <= len(log_events):
                by_seq.setdefault(r.seq, []).append(r)
        used: set[int] = set()
        for idx, ev in enumerate(log_events):
            for r in by_seq.pop(idx, []):
                apply(r)
            vehicle_until(ev.now_ns * 1e-9)
            if ev.kind == input_log.TICK:
                emit(core.tick(ev.rx_ns * 1e-9, ev.now_ns * 1e-9))
                note_state()
                continue
            kind = 0 if ev.kind == input_log.POSE else 1
            q = by_key.get((kind, ev.stamp_ns))
            if not q:
                if ev.stamp_ns < first_in_bag_ns.get(kind, 1 << 62):
                    rep.inputs_before_recording += 1
                else:
                    rep.inputs_missing += 1
                continue
            e = q.popleft()
            used.add(id(e))
            logged_upto_ns = max(logged_upto_ns, ev.stamp_ns)
            feed(e[2], e[3], ev.rx_ns * 1e-9, ev.now_ns * 1e-9, bool(ev.superseded))
            if progress and idx % 2000 == 0:
                progress(idx / max(1, len(log_events) + len(mocap)))
        n_logged = len(log_events)
        for r in by_seq.pop(n_logged, []):
            apply(r)
        rep.inputs_unused = sum(1 for e in mocap if id(e) not in used and e[0] <= logged_upto_ns)
        if rep.inputs_missing:
            rep.warnings.append(f"{rep.inputs_missing} poses/twists the controller handled are not in the bag "
                                "(the recorder lost them): the replay cannot be exact")
        # What the log does not cover (its last batch was not published before the controller stopped):
        # by derivation, below.
        mocap = [e for e in mocap if id(e) not in used and e[0] > logged_upto_ns]
        requests = [r for r in requests if r.seq is None or r.seq > n_logged]
        ticks = [ns for ns in ticks if ns > logged_upto_ns and ns not in replayed]

    # 2. Derived (older bags, and the tail after the log): samples in stamp order, each handled at
    # receive time = ROS clock = its stamp; requests after the sample they name; watchdog ticks at the
    # stamps of the commands that no sample explains.
    by_after: dict[float | None, list[Request]] = {}
    for r in requests:
        by_after.setdefault(r.after_s, []).append(r)
    mocap_after = {stamp_to_s(e[3].header.stamp) for e in mocap} | set(stamp_ns_of)
    # Requests whose sample is missing from the bag go in by their time, with the ticks.
    unplaced = [r for a, rs in by_after.items() if a is not None and a not in mocap_after for r in rs]
    rep.requests_unplaced = len(unplaced)
    timed = sorted([(ns * 1e-9, None) for ns in ticks] + [(r.t_s, r) for r in unplaced], key=lambda e: e[0])

    def run_timed(t: float, r: Request | None) -> None:
        vehicle_until(t)
        if r is None:
            emit(core.tick(t))
        else:
            apply(r)
        note_state()
    if not n_logged:
        for r in by_after.get(None, []):
            apply(r)
    elif core.input.last is not None:           # requests after the log's last accepted sample
        for r in by_after.pop(core.input.last.stamp_s, []):
            apply(r)
    ti = 0
    last_seen = None if core.input.last is None else core.input.last.stamp_s
    n = len(mocap)
    for i, (t_ns, _, topic, m) in enumerate(mocap):
        s = stamp_to_s(m.header.stamp)          # also the replay's receive time and ``now``
        while ti < len(timed) and timed[ti][0] <= s:
            run_timed(*timed[ti])
            ti += 1
        vehicle_until(s)
        feed(topic, m, s, s)
        last = core.input.last
        if last is not None and last.stamp_s != last_seen:
            last_seen = last.stamp_s
            for r in by_after.pop(last_seen, []):
                apply(r)
        if progress and i % 2000 == 0:
            progress((n_logged + i) / max(1, n_logged + n))
    for e in timed[ti:]:
        run_timed(*e)
    vehicle_until(math.inf)
    if recorded:
        # Compared over the window the recorder saw commands in: before it, the recorder had not yet
        # subscribed to command_wrench; after it, the controller had stopped while the sim (stopped
        # after it) still published a last pose.
        first_cmd, last_cmd = min(recorded), max(recorded)
        for ns in [ns for ns in replayed if ns < first_cmd or ns > last_cmd]:
            del replayed[ns]
            rep.outside_window += 1
        if rep.outside_window:
            rep.warnings.append(f"{rep.outside_window} replayed commands stamped outside the recorded ones "
                                "(before the recorder subscribed, or after the controller stopped): not compared")
    rep.commands_replayed = len(replayed)
    # note_state() keeps only changes; the latched flight_state may repeat a state when re-sent
    rep.states_recorded = _dedupe(rep.states_recorded)
    rep.states_replayed = states if rep.states_recorded else []      # nothing recorded: nothing to compare

    # --- compare -------------------------------------------------------------------------------
    for f in WRENCH_FIELDS:
        rep.fields[f"command_wrench {f}"] = FieldDiff()
    for ns in sorted(set(recorded) | set(replayed)):
        a, b = recorded.get(ns), replayed.get(ns)
        if a is None:
            rep.only_replayed += 1
            continue
        if b is None:
            rep.only_recorded += 1
            continue
        for f, x, y in zip(WRENCH_FIELDS, a, b):
            rep.fields[f"command_wrench {f}"].add(ns * 1e-9, y - x, tolerance)
    for s in SIGNALS:
        if not signals[s]:
            continue
        fd = [FieldDiff(), FieldDiff(), FieldDiff()]
        for ns, a in sorted(signals[s].items()):
            b = replayed_sig[s].get(ns)
            if b is None:
                continue
            for k in range(3):
                fd[k].add(ns * 1e-9, b[k] - a[k], tolerance)
        for k, axis in enumerate("xyz"):
            rep.fields[f"{s} {axis}"] = fd[k]
    return rep
