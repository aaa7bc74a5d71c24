"""`quadfly bag rerun` against a second run of the controller core: a flight made by feeding the core
the way the node does (controller_node.py: input log, request log, exact pose stamps on the commands),
written into a bag with the suite's writer, replayed. The flight has what a loaded machine gives a real
controller: a 160 ms stall after which a burst arrives at once (the watchdog goes to LEVEL_HOLD and
back, which restarts the law), a twist handled before its pose, a pose the controller never got (it is
in the bag), and a receive clock that is not the ROS clock. Oracle: the commands the core produced."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from helpers import CONFIG
from quad_bringup import config
from quad_flight_data.bag_format import qos, typestore
from quad_flight_data.bag_reader import Bag
from quad_flight_data.bag_writer import BagWriter
from quad_flight_data.rerun import rerun
from quad_sosm_control import input_log
from quad_sosm_control.flight_core import FlightCore
from quad_sosm_control.mocap_input import PoseIn, TwistIn
from quad_sosm_control.request_log import Request

TS = typestore()
T = TS.types
PARAMS = config.load_controller([CONFIG / "controller_flight_75hz.yaml", CONFIG / "controller_sim.yaml"])   # no bridge
PERIOD_NS = 13_333_333                    # 75 Hz
T0_NS = 1_700_000_000_000_000_000        # stamps: a wall clock (a real flight)
ROS_MINUS_RX_NS = 5_000_000_000          # the receive clock (steady) is not the ROS clock
STALL = range(300, 312)                  # received together after the pose of 312: a 160 ms stall
TWIST_FIRST, NEVER_RECEIVED = 400, 500
N = 700


def _time(ns: int):
    return T["builtin_interfaces/msg/Time"](*divmod(ns, 10**9))


def _header(ns: int):
    return T["std_msgs/msg/Header"](_time(ns), "world")


def sample(k: int) -> tuple[int, tuple, tuple]:
    """Stamp [ns], position, velocity: on the ground, then climbing to 1 m over 5 s and holding."""
    t = k * PERIOD_NS * 1e-9
    climb = k >= 40
    z = min(1.0, 0.2 * (t - 40 * PERIOD_NS * 1e-9)) if climb else 0.0
    vz = 0.2 if climb and z < 1.0 else 0.0
    return T0_NS + k * PERIOD_NS, (0.001 * (k % 3), 0.0, z), (0.0, 0.0, vz)


def fly(tmp_path: Path) -> tuple[Path, dict[int, tuple]]:
    """The flight: the core fed as controller_node.py feeds it. Returns the bag and the commands."""
    core = FlightCore(PARAMS)
    log = input_log.InputLog()
    cmds: dict[int, tuple] = {}
    stamps: dict[float, int] = {}          # the node's _remember: float stamp -> exact ns
    bag = tmp_path / "bag"
    w = BagWriter(bag)
    topics = {"/vrpn_mocap/quad/pose": ("geometry_msgs/msg/PoseStamped", qos(False, False)),
              "/vrpn_mocap/quad/twist": ("geometry_msgs/msg/TwistStamped", qos(False, False)),
              "/command_wrench": ("geometry_msgs/msg/WrenchStamped", qos(True, False)),
              "/sosm_controller/requests": ("std_msgs/msg/String", qos(True, True)),
              "/sosm_controller/input_log": ("std_msgs/msg/String", qos(True, True))}
    for name, (typ, q) in topics.items():
        w.add_topic(name, typ, [q])

    def write(topic: str, log_ns: int, msg) -> None:
        w.write(topic, log_ns, TS.serialize_cdr(msg, topics[topic][0]))

    def publish(cmd, rx_ns: int) -> None:
        if cmd is None:
            return
        ns = stamps.get(cmd.stamp_s, int(round(cmd.stamp_s * 1e9)))
        cmds[ns] = (cmd.thrust_n, *cmd.torque_flu)
        wr = T["geometry_msgs/msg/Wrench"](T["geometry_msgs/msg/Vector3"](0.0, 0.0, float(cmd.thrust_n)),
                                           T["geometry_msgs/msg/Vector3"](*(float(v) for v in cmd.torque_flu)))
        write("/command_wrench", rx_ns, T["geometry_msgs/msg/WrenchStamped"](_header(ns), wr))

    def event(kind: str, k: int, now: int) -> None:
        stamp, pos, vel = sample(k)
        rx_ns = now - ROS_MINUS_RX_NS
        if kind == "p":
            stamps[_s(stamp)] = stamp
            log.add(input_log.POSE, stamp, rx_ns, now)
            cmd = core.on_pose(PoseIn(_s(stamp), "world", pos, (1.0, 0.0, 0.0, 0.0)), rx_ns * 1e-9, now * 1e-9)
        else:
            log.add(input_log.TWIST, stamp + 2000, rx_ns, now)
            cmd = core.on_twist(TwistIn(_s(stamp + 2000), "world", vel, (0.0, 0.0, 0.0)), rx_ns * 1e-9, now * 1e-9)
        publish(cmd, now)

    def request(name: str, now: int) -> None:
        rx_ns = now - ROS_MINUS_RX_NS
        ok, msg = getattr(core, name)(now * 1e-9, rx_ns * 1e-9)
        assert ok, msg
        last = core.input.last
        r = Request(now * 1e-9, last.stamp_s, name, ok, msg, None, log.count, rx_ns)
        write("/sosm_controller/requests", now, T["std_msgs/msg/String"](r.to_json()))

    # receive schedule on the ROS clock: (now_ns, kind, k); poses at their stamp + 1 ms, twists 10 µs after
    arrivals = []
    for k in range(N):
        stamp = sample(k)[0]
        rx = stamp + 1_000_000 if k not in STALL else sample(STALL.stop)[0] + 1_000_000
        if k != NEVER_RECEIVED:
            arrivals.append((rx + (20_000 if k == TWIST_FIRST else 0), "p", k))
        arrivals.append((rx + (0 if k == TWIST_FIRST else 10_000), "t", k))
    arrivals.sort()
    ticks = iter(range(T0_NS, T0_NS + N * PERIOD_NS, 10_000_000))      # watchdog: 10 ms
    tick = next(ticks)
    for now, kind, k in arrivals:
        while tick < now:
            n = len(core.supervisor.transitions)
            cmd = core.tick((tick - ROS_MINUS_RX_NS) * 1e-9, tick * 1e-9)
            if cmd is not None or len(core.supervisor.transitions) != n:
                log.add(input_log.TICK, 0, tick - ROS_MINUS_RX_NS, tick)
            publish(cmd, tick)
            tick = next(ticks)
        event(kind, k, now)
        if kind == "t" and k == 10:
            request("arm", now + 100_000)
        if kind == "t" and k == 20:
            request("takeoff", now + 100_000)
        if log.due(now - ROS_MINUS_RX_NS) or k == N - 1:
            write("/sosm_controller/input_log", now, T["std_msgs/msg/String"](log.take()))
    for k in range(N):                   # the bag holds every sample, the one the controller never got too
        stamp, pos, vel = sample(k)
        P = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](*pos), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0))
        write("/vrpn_mocap/quad/pose", stamp + 1_000_000, T["geometry_msgs/msg/PoseStamped"](_header(stamp), P))
        tw = T["geometry_msgs/msg/Twist"](T["geometry_msgs/msg/Vector3"](*vel), T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0))
        write("/vrpn_mocap/quad/twist", stamp + 1_010_000, T["geometry_msgs/msg/TwistStamped"](_header(stamp + 2000), tw))
    w.close()
    news = [t.new for t in core.supervisor.transitions]
    assert "TAKING_OFF/LEVEL_HOLD" in news or "FLYING/LEVEL_HOLD" in news, news     # the stall was felt
    assert "DISARMED" not in news[-1], news
    return bag, cmds


def _s(ns: int) -> float:
    return ns // 10**9 + (ns % 10**9) * 1e-9          # as stamp_to_s does it from the header


def test_the_input_log_makes_the_replay_exact_where_derived_times_are_not(tmp_path):
    bag, cmds = fly(tmp_path)
    assert len(cmds) > 600
    rep = rerun(Bag(bag), PARAMS)
    d = rep.as_dict()
    assert rep.identical, json.dumps(d, indent=1)[:3000]
    assert d["input_log"] and d["inputs_missing"] == 0 and d["inputs_unused"] == 1    # the pose it never got
    assert d["commands_replayed"] == d["commands_recorded"] == len(cmds)
    assert all(f["max_abs"] == 0.0 for f in d["fields"].values())
    # The same bag without the input log: receive times derived from the stamps cannot see the stall
    # nor the pose the controller never got: commands the flight did not make, and not the ones it did.
    stripped = tmp_path / "no_log"
    with BagWriter(stripped) as w:
        src = Bag(bag)
        keep = [n for n in src.topics if n != "/sosm_controller/input_log"]
        for name in keep:
            w.add_topic(name, src.topics[name].msgtype, [qos(True, True)])
        for topic, t_ns, data in src.messages(keep):
            w.write(topic, t_ns, data)
    old = rerun(Bag(stripped), PARAMS)
    assert not old.identical
    # the LEVEL_HOLD commands of the stall, and the poses of the burst the controller dropped
    assert old.only_recorded > 0 and old.only_replayed > 0
