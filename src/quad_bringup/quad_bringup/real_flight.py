"""``quadfly flight --real``: a real flight from the ground station. No ROS here (the clients are
bringup_node.OperatorNode).

1. lease the real-flight domain host-wide (purpose "real flight"; ``--domain-id``, else $ROS_DOMAIN_ID,
   else 0; discovery range as the lab's environment sets it), so no simulated flight can take it;
2. start the recorder, the bridge (serial device and key from the command line) and the controller
   (tracking mode; ``safety.require_vehicle_link`` and ``safety.require_preflight`` forced true,
   both read-only in the running node) as processes, logs in DIR/logs;
3. the preflight report (printed, DIR/preflight.json and .txt): params files with their sha256, motion
   capture rate and age, the stage's heartbeat, link RTT and loss, fence, battery, every interlock row;
   it passes when every arming row passes and the mocap rate and link figures are within limits
   (``quadfly_flight`` in config/real_flight.yaml); only then ``~/preflight_passed`` is called,
   and the controller, which re-checks its own rows, unlocks arming;
4. the operator console (teleop) on this terminal; on quit or Ctrl-C everything is stopped (the bridge
   leaves minimum pulses).
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from quad_common.config import ConfigError, Validated, param

from .processes import NodeSpec, ProcessGroup


@dataclass(frozen=True)
class FlightParams(Validated):
    settle_s: float = param("the preflight waits this long after the nodes are up (mocap rate, RTT samples)", "s",
                            lo=0.5, hi=120.0)
    timeout_s: float = param("the preflight gives up after this", "s", lo=1.0, hi=600.0)
    mocap_rate_min_hz: float = param("motion capture must arrive at least this fast", "Hz", lo=1.0, hi=10000.0)
    link_rtt_p95_max_s: float = param("the link's RTT p95 must be below this", "s", lo=0.001, hi=5.0)
    link_loss_max: float = param("the TIMESYNC loss must be at most this", "", lo=0.0, hi=1.0)
    link_answers_min: int = param("the preflight waits for at least this many TIMESYNC answers", "", lo=1, hi=1000)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def real_env(domain_id: int | None):
    """The real flight's environment and its domain lease (purpose "real flight")."""
    from quad_common.domain import lease
    if domain_id is None:
        domain_id = int(os.environ.get("ROS_DOMAIN_ID") or 0)
    lz = lease("real flight", domain_id)
    env = dict(os.environ, ROS_DOMAIN_ID=str(lz.domain), PYTHONUNBUFFERED="1")
    return env, lz


def node_specs(out: Path, rigid_body: str, serial_port: str, key_file: Path, ctrl_files, bridge_files,
               recorder_files) -> list[NodeSpec]:
    return [NodeSpec("recorder", "quad_recorder", list(recorder_files), {"bag_path": str(out / "bag")},
                     sched="background"),
            NodeSpec("quad_bridge", "quad_bridge", list(bridge_files),
                     {"link.transport": "serial", "link.serial_device": serial_port, "link.key_file": str(key_file),
                      "link.require_signed": "true"}, sched="realtime"),
            NodeSpec("sosm_controller", "sosm_controller", list(ctrl_files),
                     {"rigid_body": rigid_body, "safety.require_vehicle_link": "true",
                      "safety.require_preflight": "true"}, sched="realtime")]


def evaluate(view: dict, rate_hz: float, rows: list[dict] | None, p: FlightParams, arm_checks) -> list[dict]:
    """The report's rows of the bringup's own (mocap rate, link) and the controller's arming rows."""
    link = view.get("link") or {}

    def num(k):
        try:
            return float(link.get(k))
        except (TypeError, ValueError):
            return float("nan")
    p95, loss, answered = num("rtt_p95_s"), num("timesync_loss"), num("timesync_answered")
    out = [{"name": "mocap_rate", "ok": rate_hz >= p.mocap_rate_min_hz,
            "detail": f"{rate_hz:.1f} Hz (minimum {p.mocap_rate_min_hz:g} Hz)"},
           {"name": "link_rtt", "ok": p95 < p.link_rtt_p95_max_s and answered >= p.link_answers_min,
            "detail": f"RTT median {link.get('rtt_median_s') or '-'} s, p95 {link.get('rtt_p95_s') or '-'} s over "
                      f"{link.get('timesync_answered') or 0} answers (limit {p.link_rtt_p95_max_s} s)"},
           {"name": "link_loss", "ok": loss <= p.link_loss_max,
            "detail": f"TIMESYNC loss {link.get('timesync_loss') or '-'} (limit {p.link_loss_max})"}]
    if rows is None:
        return out + [{"name": "controller_preflight", "ok": False, "detail": "the controller's ~/preflight did not answer"}]
    for r in rows:
        r = dict(r)
        if r["name"] not in arm_checks:
            r["informational"] = True          # take-off rows (stage armed ...) and the acknowledgement itself
        out.append(r)
    return out


def passed(rows: list[dict]) -> bool:
    return all(r["ok"] for r in rows if not r.get("informational"))


def report_text(rep: dict) -> str:
    lines = [f"PREFLIGHT {'PASSED' if rep['passed'] else 'FAILED'}  ({rep['rigid_body']}, domain {rep['ros_domain_id']}, "
             f"{rep['serial_port']})", "params files:"]
    lines += [f"  {f['path']}  sha256 {f['sha256']}" for f in rep["params_files"]]
    m, v = rep["mocap"], rep["vehicle"] or {}
    lines += [f"mocap: {m['rate_hz']:.1f} Hz, age {m['age_s'] if m['age_s'] is None else round(m['age_s'], 3)} s",
              f"vehicle: heartbeat {v.get('heartbeat_age_s')} s ago, stage {v.get('stage_state')}, battery "
              f"{v.get('battery_v')} V, killed {v.get('killed')}",
              f"link: RTT median {rep['link'].get('rtt_median_s')} s, p95 {rep['link'].get('rtt_p95_s')} s, loss "
              f"{rep['link'].get('timesync_loss')}, one way {rep['link'].get('link_latency_s')} s",
              f"fence: {rep['fence']}",
              "scheduling: " + ", ".join(f"{n} {a}" for n, a in (rep.get("scheduling") or {}).items())]
    for r in rep["rows"]:
        mark = "  .. " if r.get("informational") else ("  ok " if r["ok"] else "  FAIL")
        lines.append(f"{mark} {r['name']:<22} {r['detail']}")
    lines.append(f"acknowledged by the controller: {rep['acknowledged']}")
    return "\n".join(lines)


def preflight(node, out: Path, p: FlightParams, files: list[Path], info: dict, fence: dict, say) -> dict:
    """Collect, evaluate, write; acknowledge to the controller when it passed."""
    from quad_sosm_control.safety import ARM_CHECKS
    t_end = time.monotonic() + p.timeout_s
    node.spin_for(p.settle_s)
    rows_ctrl, rep = None, None
    while True:
        answer: dict = {}
        if node.clients_["preflight"].service_is_ready():
            node.call("preflight", lambda ok, msg: answer.update(msg=msg))
            t_ans = time.monotonic() + 5.0
            while "msg" not in answer and time.monotonic() < t_ans:
                node.spin_for(0.05)
        try:
            rows_ctrl = json.loads(answer["msg"]) if "msg" in answer else None
        except ValueError:
            rows_ctrl = None
        rows = evaluate(node.view, node.mocap_rate_hz(), rows_ctrl, p, ARM_CHECKS)
        ms = node.view.get("mocap_stamp_s")
        rep = {"passed": passed(rows), **info, "params_files": [{"path": str(f), "sha256": sha256(f)} for f in files],
               "mocap": {"rate_hz": node.mocap_rate_hz(), "age_s": None if ms is None else node.now_s() - ms},
               "vehicle": node.view.get("vehicle"), "link": node.view.get("link") or {}, "fence": fence,
               "rows": rows, "acknowledged": None, "t_wall": time.time()}
        if rep["passed"] or time.monotonic() > t_end:
            break
        say("preflight: waiting (" + "; ".join(f"{r['name']}: {r['detail']}" for r in rows
                                                if not r['ok'] and not r.get('informational')) + ")")
        node.spin_for(1.0)
    if rep["passed"]:
        ack: dict = {}
        node.call("preflight_passed", lambda ok, msg: ack.update(ok=ok, msg=msg))
        t_ans = time.monotonic() + 5.0
        while "ok" not in ack and time.monotonic() < t_ans:
            node.spin_for(0.05)
        rep["acknowledged"] = ack.get("msg", "no answer")
        rep["passed"] = bool(ack.get("ok"))
    (out / "preflight.json").write_text(json.dumps(rep, indent=2) + "\n")
    (out / "preflight.txt").write_text(report_text(rep) + "\n")
    return rep


def flight(out: Path, rigid_body: str, serial_port: str, key_file: Path, ctrl_files, bridge_files, recorder_files,
           flight_params: FlightParams, teleop_params, domain_id: int | None = None, console: bool = True,
           say=lambda s: print(s, file=sys.stderr, flush=True)) -> int:
    from . import config
    from quad_bridge.mavlink_link import read_key_file
    read_key_file(key_file)                                  # a missing or world-readable key fails here
    if not Path(serial_port).exists():
        raise ConfigError(f"--serial-port {serial_port}: no such device (the radio plugged in? docs/real-flight.md)")
    ctrl = config.load_controller(list(ctrl_files))
    config.load_bridge(list(bridge_files))
    if ctrl.mode != "tracking":
        say(f"[flight] the controller file flies {ctrl.mode} mode: a real flight should fly tracking mode "
            "(integral action; docs/tracking-mode.md)")
    out.mkdir(parents=True, exist_ok=True)
    if (out / "bag").exists():
        raise ConfigError(f"{out / 'bag'} exists already (a bag is never overwritten): give another --out")
    env, lz = real_env(domain_id)
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"])
    say(f"[flight] real flight on ROS_DOMAIN_ID={lz.domain} (leased: no simulated flight can take it), discovery "
        f"{os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET (default)')}, logs in {out / 'logs'}/")
    group = ProcessGroup(out / "logs", env)
    node = None
    try:
        for spec in node_specs(out, rigid_body, serial_port, key_file, ctrl_files, bridge_files, recorder_files):
            group.start(spec)
        (out / "pids.json").write_text(json.dumps({n: p.pid for n, p in group.procs.items()}) + "\n")
        from .bringup_node import OperatorNode, ros_init, ros_shutdown
        ros_init()
        node = OperatorNode(rigid_body)
        s = ctrl.safety
        fence = {"arena_min_enu_m": list(s.arena_min_enu_m), "arena_max_enu_m": list(s.arena_max_enu_m),
                 "land_margin_m": s.fence_land_margin_m, "off_margin_m": s.fence_off_margin_m}
        files = [Path(f) for f in (*ctrl_files, *bridge_files, *recorder_files)]
        node.spin_for(1.0)                  # the nodes' threads up before they are made SCHED_FIFO
        info = {"rigid_body": rigid_body, "serial_port": serial_port, "ros_domain_id": lz.domain,
                "key_file": str(key_file), "scheduling": group.promote_realtime(this_process="operator")}
        rep = preflight(node, out, flight_params, files, info, fence, say)
        print(report_text(rep), flush=True)
        dead = group.dead()
        if dead:
            say("[flight] node(s) exited: " + ", ".join(f"{n} (code {c}):\n{group.log_tail(n)}" for n, c in dead.items()))
            return 1
        if not rep["passed"]:
            say(f"[flight] preflight FAILED: arming stays locked; the report is in {out}/preflight.txt")
            return 1
        say("[flight] preflight passed: arming is unlocked; the console is yours")
        if not console:
            while not group.dead():
                node.spin_for(0.5)
            return 1
        from .teleop import Console
        Console(node, teleop_params).run()
        return 0
    except KeyboardInterrupt:
        say("[flight] interrupted: stopping the nodes")
        return 1
    finally:
        import signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        group.stop_all(last=("recorder",))
        if node is not None:
            node.destroy_node()
            ros_shutdown()
        signal.signal(signal.SIGINT, signal.default_int_handler)
        lz.release()
