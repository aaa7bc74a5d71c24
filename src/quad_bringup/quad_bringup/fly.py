"""``quadfly fly``: the simulator and the controller as separate ROS 2 processes started with their
params files (what a launch file does), the standard mission flown through the controller's services,
a tracking summary and plots; everything torn down at the end, whatever happens."""
from __future__ import annotations

import json
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from quad_common.config import ConfigError
from quad_common.domain import realtime_turn

from . import config
from .mission import Mission
from .processes import NodeSpec, ProcessGroup, executable


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def ros_env(domain_id: int | None, purpose: str = "quadfly fly"):
    """The environment for the nodes and the lease of their domain: a ROS domain of the flight's own,
    host-wide (quad_common.domain), and discovery on this host only.

    An inherited ``ROS_DOMAIN_ID`` is ignored (it may be a real flight's): without ``domain_id`` a free
    domain is leased; an explicit one is refused while another flight on this host holds it. The
    simulator impersonates vrpn_mocap and must never share a domain with a real vehicle's controller."""
    from quad_common.domain import lease
    lz = lease(purpose, domain_id)
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(lz.domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env, lz


# CPU scheduling of the nodes in real time (processes.py): the chain that closes the loop (the sim as the
# world, controller, bridge, link) at nice -10, the recorder at +10: it has queues, the chain has deadlines
# (PX4 runs its logger at a low priority for the same reason); every participant's DDS threads SCHED_FIFO.
# Lockstep flights keep the default (docs/design.md, "CPU priority": niced either way, something outside
# the lockstep loop fell behind on a busy host).
REALTIME, RECORDER = "realtime", "background"


def node_specs(sim_files, ctrl_files, lockstep: bool, ctrl_overrides=None, sim_overrides=None):
    ctrl_params = {"use_sim_time": "true" if lockstep else "false", **(ctrl_overrides or {})}
    sched = "normal" if lockstep else REALTIME
    return [NodeSpec("quad_sim", "quad_sim", list(sim_files), dict(sim_overrides or {}), sched=sched),
            NodeSpec("sosm_controller", "sosm_controller", list(ctrl_files), ctrl_params, sched=sched)]


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


# The default link of a HIL flight is a realistic radio (a SiK/XBee at 57 600 baud): one way 25 ± 5 ms
# (the shaper's fixed latency plus a uniform extra in [0, jitter]: 20 + [0, 10] ms), 1 % of the frames lost.
RADIO_LATENCY_S, RADIO_JITTER_S, RADIO_LOSS = 0.020, 0.010, 0.01


@dataclass(frozen=True)
class HilSpec:
    """Hardware in the loop: controller -> bridge -> MAVLink -> [shaper] -> onboard stage -> sim."""

    link: str = "udp"              # udp | serial (a pty pair through the shaper, at ``baud``)
    baud: int = 57600
    loss: float = RADIO_LOSS
    latency_s: float = RADIO_LATENCY_S
    jitter_s: float = RADIO_JITTER_S
    corruption: float = 0.0
    garbage_per_s: float = 0.0
    shaper: bool = True            # udp may go direct; serial always needs the shaper (it makes the ptys)
    bridge_files: tuple = ()
    encoding: str = "pwm"


def start_hil(group: ProcessGroup, out: Path, hil: HilSpec, key_file: Path) -> tuple[dict, dict]:
    """Start the shaper (if any); return the -p overrides of the bridge and of the sim's stage."""
    bridge, stage = {"link.key_file": str(key_file), "link.require_signed": "true", "encoding": hil.encoding}, {
        "stage_link.key_file": str(key_file), "stage_link.require_signed": "true"}
    shaper_args = ["--baud", str(hil.baud if hil.link == "serial" else 0), "--latency", str(hil.latency_s),
                   "--jitter", str(hil.jitter_s), "--loss", str(hil.loss), "--corruption", str(hil.corruption),
                   "--garbage", str(hil.garbage_per_s)]
    ready = out / "shaper.ready"
    if ready.exists():
        ready.unlink()
    if hil.link == "udp":
        p_bridge, p_stage = free_udp_port(), free_udp_port()
        bridge.update({"link.transport": "udp", "link.udp_local": f"127.0.0.1:{p_bridge}"})
        stage.update({"stage_link.transport": "udp", "stage_link.udp_local": f"127.0.0.1:{p_stage}",
                      "stage_link.udp_remote": "''"})
        if hil.shaper:
            pa, pb = free_udp_port(), free_udp_port()
            group.start_argv("shaper", [executable("quad_link_shaper"), "udp", "--a-port", str(pa), "--b-port", str(pb),
                                        "--b-remote", f"127.0.0.1:{p_stage}", "--ready-file", str(ready), *shaper_args],
                             sched=REALTIME)
            bridge["link.udp_remote"] = f"127.0.0.1:{pa}"
        else:
            bridge["link.udp_remote"] = f"127.0.0.1:{p_stage}"
    else:
        a, b = out / "tty_bridge", out / "tty_vehicle"
        group.start_argv("shaper", [executable("quad_link_shaper"), "pty", "--link-a", str(a), "--link-b", str(b),
                                    "--ready-file", str(ready), *shaper_args], sched=REALTIME)
        bridge.update({"link.transport": "serial", "link.serial_device": str(a), "link.baud": str(hil.baud)})
        stage.update({"stage_link.transport": "serial", "stage_link.serial_device": str(b),
                      "stage_link.baud": str(hil.baud)})
    if "shaper" in group.procs:
        end = time.monotonic() + 20.0
        while not ready.exists():
            if time.monotonic() > end or group.dead():
                raise RuntimeError(f"link shaper did not start:\n{group.log_tail('shaper')}")
            time.sleep(0.05)
    return bridge, stage


def fly(out: Path, sim_files, ctrl_files, mission_file, domain_id: int | None = None,
        wall_timeout_s: float = 600.0, ctrl_overrides=None, sim_overrides=None, progress: bool = True,
        hil: HilSpec | None = None, key_file: Path | None = None, on_flying=None,
        record: bool = True, recorder_files=None, recorder_overrides=None) -> dict:
    """``on_flying(group, node)``: called once when the controller reports FLYING (tests inject faults).
    ``record``: every topic into ``out/bag`` (quad_recorder, config/recorder.yaml); the plots then
    come from that bag.

    One time base for summary.json, the printed table and every figure: seconds after the mission's
    arm request, on the flight's clock (simulated in lockstep, ROS time in real time), whose value at
    the arm request is ``t0_s``. recording.json keeps the stamps as received (that clock)."""
    out.mkdir(parents=True, exist_ok=True)
    bag_dir = out / "bag"
    if record and bag_dir.exists():
        raise ConfigError(f"{bag_dir} exists already (a bag is never overwritten): give another --out")
    recorder_files = list(recorder_files or [config.config_dir() / "recorder.yaml"])
    sim_overrides = dict(sim_overrides or {})
    if hil is not None:
        d = config.config_dir()
        sim_files = list(sim_files) + [d / "sim_hil.yaml"]
    else:       # no bridge: no vehicle link for the controller's interlocks to require
        ctrl_files = list(ctrl_files) + [config.config_dir() / "controller_sim.yaml"]
    # Validate every file before anything starts: a bad value is reported here, by file and name.
    sim_p = config.load_sim_node(sim_files) if hil is None else None
    if hil is not None:
        if hil.encoding != "pwm":
            raise ConfigError(f"--hil --encoding {hil.encoding}: the onboard stage (firmware/pwm_stage) takes the pwm "
                              "encoding only; actuator_controls is for a flight stack that mixes onboard "
                              "(docs/vehicle-link.md)")
        bridge_files = list(hil.bridge_files) or [config.config_dir() / "bridge.yaml"]
        config.load_bridge(bridge_files)
        from quad_bridge.mavlink_link import write_key_file
        if key_file is None:
            key_file = out / "link.key"
            write_key_file(key_file, force=True)      # a key of this flight only
        sim_p = config.load_sim_node(sim_files)
    ctrl_p = config.load_controller(ctrl_files)
    mission_p = config.load_mission(mission_file)
    if abs(mission_p.takeoff_height_m - ctrl_p.supervisor.takeoff_height_m) > 1e-9:
        raise ConfigError(f"{mission_file}: takeoff_height_m = {mission_p.takeoff_height_m} differs from the "
                          f"controller's supervisor.takeoff_height_m = {ctrl_p.supervisor.takeoff_height_m}")
    lockstep = sim_p.mode == "lockstep" and hil is None
    inherited = os.environ.get("ROS_DOMAIN_ID")
    env, domain_lease = ros_env(domain_id)
    if inherited is not None and domain_id is None and inherited != env["ROS_DOMAIN_ID"]:
        _say(f"[fly] ROS_DOMAIN_ID={inherited} from the environment ignored: a simulated flight leases a "
             f"domain of its own (--domain-id to choose one)")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    _say(f"[fly] ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE="
         f"{env['ROS_AUTOMATIC_DISCOVERY_RANGE']}  sim {sim_p.mode}, logs in {out / 'logs'}/")

    turn = None if lockstep else realtime_turn("quadfly fly --hil", _say)
    group = ProcessGroup(out / "logs", env)
    old_term = signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    mission = Mission(mission_p)
    node = None
    ros_started = False
    wall0 = time.monotonic()
    try:
        bridge_over = {}
        if record:      # first, so that it sees the other nodes' topics appear
            group.start(NodeSpec("recorder", "quad_recorder", recorder_files,
                                 {"bag_path": str(bag_dir), "use_sim_time": "true" if lockstep else "false",
                                  **(recorder_overrides or {})}, sched="normal" if lockstep else RECORDER))
        if hil is not None:
            bridge_over, stage_over = start_hil(group, out, hil, key_file)
            sim_overrides.update(stage_over)
            (out / "hil_endpoints.json").write_text(json.dumps({"bridge": bridge_over, "stage": stage_over}, indent=2))
        for spec in node_specs(sim_files, ctrl_files, lockstep, ctrl_overrides, sim_overrides):
            group.start(spec)
        if hil is not None:
            group.start(NodeSpec("quad_bridge", "quad_bridge", bridge_files, bridge_over, sched=REALTIME))
        from .bringup_node import MissionNode, ros_init   # after the environment is set: the domain is read at init
        ros_init()
        ros_started = True
        node = MissionNode(mission, sim_p.rigid_body, use_sim_time=lockstep, expect_vehicle=hil is not None)
        base = f"/vrpn_mocap/{sim_p.rigid_body}"
        why = node.wait_ready(60.0, (f"{base}/pose", f"{base}/twist", "/command_wrench") if record else ())
        dead = {n: c for n, c in group.dead().items() if n != "recorder"}
        if record and "recorder" in group.dead():
            why = why or f"the recorder exited (code {group.dead()['recorder']}):\n{group.log_tail('recorder')}"
        if dead:
            why = "node(s) exited: " + ", ".join(f"{n} (code {c}):\n{group.log_tail(n)}" for n, c in dead.items())
        if why:
            mission.failed = why
        else:
            if not lockstep:
                applied = group.promote_realtime(this_process="mission client")
                if progress:
                    _say("[fly] scheduling: " + ", ".join(f"{n} {a}" for n, a in applied.items()))
            flying = []

            def report(t, phase):
                if on_flying is not None and not flying and node.state == "FLYING":
                    flying.append(t)
                    on_flying(group, node)
                if progress:
                    t_rel = t - (mission.phases[0].start_s if mission.phases else t)
                    _say(f"[fly] t = {t_rel:7.2f} s {'sim' if lockstep else 'ROS time'}, "
                         f"{time.monotonic() - wall0:6.1f} s wall: {phase}")
                # A recorder that dies does not stop the flight (the bag is salvaged afterwards).
                d = {n: c for n, c in group.dead().items() if n != "recorder"}
                if d:
                    mission.failed = "node(s) exited: " + ", ".join(f"{n} (code {c})" for n, c in d.items())
            node.fly(wall_timeout_s, progress=report)
    except Exception as e:
        # rclpy, shut down under a spinning node by Ctrl-C, sometimes raises something else first
        # (seen: a pybind11 conversion error). Interrupted if the context is gone, else an error;
        # either way the nodes are stopped and the summary written below.
        from .bringup_node import ros_ok
        time.sleep(0.1)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if ros_started and not ros_ok():
            mission.failed = mission.failed or "interrupted"
            _say("[fly] interrupted: stopping the nodes")
        else:
            import traceback
            traceback.print_exc()
            mission.failed = mission.failed or f"error: {type(e).__name__}: {e}"
    except KeyboardInterrupt:
        # A second Ctrl-C (or rclpy's shutdown surfacing next to Python's KeyboardInterrupt) must not
        # cut the teardown short: ignore SIGINT until the nodes are stopped and the summary written.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        mission.failed = mission.failed or "interrupted"
        _say("[fly] interrupted: stopping the nodes")
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        group.stop_all(last=("recorder",))
        signal.signal(signal.SIGTERM, old_term)
        rec = node.rec if node is not None else {"odom": [], "ref": [], "cmd": [], "state": [], "motors": []}
        extra = {"transitions": node.transitions, "diagnostics": node.diagnostics,
                 "malformed_telemetry": node.malformed_telemetry} if node is not None else {}
        if node is not None:
            node.destroy_node()
        if ros_started:
            from .bringup_node import ros_shutdown
            ros_shutdown()
    wall = time.monotonic() - wall0
    s = mission.summary()
    sim_t = s["duration_s"] if s["phases"] else 0.0
    s.update(time_base=f"s after the arm request, t0_s on the {'simulated clock (/clock)' if lockstep else 'ROS clock'}",
             wall_s=wall, sim_s_per_wall_s=(sim_t / wall if wall > 0 else 0.0), ros_domain_id=int(env["ROS_DOMAIN_ID"]),
             sim_mode=sim_p.mode, hil=(hil.__dict__ if hil is not None else None), exit_codes={n: p.returncode for n, p in group.procs.items()},
             scheduling=dict(group.applied), **extra)
    s["plots"] = _plots(out, bag_dir if record else None, rec, s)
    (out / "summary.json").write_text(json.dumps(s, indent=2, default=str) + "\n")
    with open(out / "recording.json", "w") as f:
        json.dump(rec, f)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if turn is not None:
        turn.release()
    domain_lease.release()
    return s


def _plots(out: Path, bag_dir: Path | None, rec: dict, s: dict) -> list[str]:
    """From the bag when there is one (the figures then show what was recorded), else from what the
    mission client saw."""
    from quad_flight_data import flight_log, plots
    from quad_flight_data.bag_format import BagError
    if bag_dir is not None:
        s["bag"] = str(bag_dir)
        code = s["exit_codes"].get("recorder")
        if code not in (0, None) and not (bag_dir / "metadata.yaml").exists():
            from quad_flight_data.salvage import salvage
            try:
                rep = salvage(bag_dir, out / "bag_salvaged")
                _say(f"[fly] the recorder exited with code {code}: {rep.text().splitlines()[0]}")
                s["recorder_failure"] = {"exit_code": code, "salvaged": rep.output, "messages": rep.messages}
                bag_dir = Path(rep.output)
                s["bag"] = str(bag_dir)
            except BagError as e:
                s["recorder_failure"] = {"exit_code": code, "salvage_error": str(e)}
                bag_dir = None
    t0 = s["t0_s"] if s["phases"] else None
    if bag_dir is not None:
        try:
            from quad_flight_data.cli import plot_bag
            s["bag_summary"] = plot_bag(bag_dir, out, s["phases"], quiet=True, origin_s=t0)
            s["figures"] = s["bag_summary"].pop("figures")
            return sorted(p.name for p in out.glob("*.png"))
        except BagError as e:
            s["bag_error"] = str(e)
            _say(f"[fly] the bag cannot be read ({e}); plots from the mission client instead")
    log = flight_log.from_mission_record(rec, t0)
    s["figures"] = {}
    return [p.name for p in plots.figures(log, out, s["phases"], s["figures"])]


def print_summary(s: dict) -> None:
    """The table of summary.json's own numbers (start: s after the arm request) and each criterion."""
    print(f"mission: {s['result']}")
    print(f"{'phase':<12} {'start [s]':>9} {'dur [s]':>8} {'RMS [m]':>8} {'max [m]':>8} {'final [m]':>9}  criterion")
    for ph in s["phases"]:
        crit = f"{'ok' if ph['ok'] else 'FAILED'}: {ph['criterion']}" + (f" ({ph['detail']})" if ph["detail"] else "")
        if "rms_m" in ph:
            print(f"{ph['name']:<12} {ph['start_s']:9.2f} {ph['duration_s']:8.2f} {ph['rms_m']:8.3f} "
                  f"{ph['max_m']:8.3f} {ph['final_m']:9.3f}  {crit}")
        else:
            print(f"{ph['name']:<12} {ph['start_s']:9.2f} {ph['duration_s']:8.2f} {'':8} {'':8} {'':9}  {crit}")
    for f in s.get("failed", []):
        print(f"failed: {f['phase']}: {f['criterion']}: {f['detail']}")
    print(f"{s['duration_s']:.1f} s simulated in {s['wall_s']:.1f} s wall ({s['sim_s_per_wall_s']:.1f}x), "
          f"sim {s['sim_mode']}")
