"""``quadfly``: the suite's command line.

    quadfly fly --out DIR                 sim + controller nodes over DDS, the standard mission
    quadfly gains check                   stability margins of a gain set at a rate/latency/lag
    quadfly paper regulation --out DIR    Sec. III-B, figures + metrics.json
    quadfly paper loop --out DIR          Sec. III-C, figures + metrics.json
    quadfly paper notes                   the measurements quoted in docs/paper-notes.md
    quadfly bench sim                     speed of the 1 kHz closed loop and of each core step
    quadfly bag info|salvage|rerun|plot   flight data (quad_flight_data.cli)
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quad_common.config import ConfigError


def _paper(args) -> int:
    from . import paper
    setup = paper.PaperSetup.load(args.vehicle, args.gains, args.scenario)
    out = Path(args.out)
    if args.scenario_name == "regulation":
        m = paper.write_regulation(out, setup, progress=not args.quiet)
        print(json.dumps(m, indent=2))
        ok = all(m[a]["final_error_m"] < 0.01 for a in ("x", "y", "z"))
    else:
        m = paper.write_loop(out, setup, progress=not args.quiet)
        print(json.dumps(m, indent=2))
        ok = m["recovered"] and m["loops_completed"] == setup.scenarios.loop.loop_count
    print(f"figures and metrics.json written to {out}/", file=sys.stderr)
    return 0 if ok else 1


def _notes(args) -> int:
    from . import paper_notes
    paper_notes.main(progress=not args.quiet)
    return 0


def _fly(args) -> int:
    from . import config, fly
    d = config.config_dir()
    sim_files = args.sim or [d / "paper_vehicle.yaml", d / "sim_flight.yaml"]
    ctrl_files = args.controller or [d / "controller_flight_75hz.yaml"]
    hil = None
    if args.hil:
        radio = {k: v for k, v in (("loss", args.loss), ("latency_s", args.latency), ("jitter_s", args.jitter))
                 if v is not None}
        hil = fly.HilSpec(link=args.link, baud=args.baud, corruption=args.corruption, garbage_per_s=args.garbage,
                          shaper=not args.no_shaper, bridge_files=tuple(args.bridge or ()), encoding=args.encoding,
                          **radio)
    s = fly.fly(Path(args.out), sim_files, ctrl_files, args.mission or d / "mission.yaml", args.domain_id,
                args.timeout, progress=not args.quiet, hil=hil, key_file=Path(args.key_file) if args.key_file else None,
                record=not args.no_record, recorder_files=args.recorder)
    fly.print_summary(s)
    print(f"summary.json, plots and logs in {args.out}/", file=sys.stderr)
    return 0 if s["result"] == "success" else 1


def _keygen(args) -> int:
    from quad_bridge.mavlink_link import write_key_file
    write_key_file(args.file)
    print(f"wrote {args.file} (mode 600); give the same file to quad_bridge (link.key_file) and to the "
          f"vehicle's stage", file=sys.stderr)
    return 0


def _gains(args) -> int:
    from . import config, margins
    d = config.config_dir()
    tracking = None
    if args.controller:
        ctrl = config.load_controller([args.controller])
        gains = ctrl.gains
        tracking = ctrl.tracking if ctrl.mode == "tracking" else None
    elif args.gains:
        gains = config.load_gains(args.gains)
    else:
        raise ConfigError("gains check: give --gains FILE (paper mode) or --controller FILE (its mode)")
    plant = config.load_plant(args.vehicle or d / "paper_vehicle.yaml")
    motors = config.load_sim_node([args.vehicle or d / "paper_vehicle.yaml", args.sim or d / "sim_flight.yaml"]).motors
    import dataclasses
    motors = dataclasses.replace(motors, time_constant_s=args.motor_lag)
    spec = margins.LoopSpec(args.rate, args.latency, plant.vehicle, motors, args.link_latency)
    res = margins.margins(spec, gains, tracking)
    print(json.dumps(res, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0 if res["stable"] else 1


def _bench(args) -> int:
    from . import bench
    if args.bench_cmd == "bridge":
        res = bench.bench_bridge(args.commands)
        bench.print_bridge(res)
    elif args.bench_cmd == "control":
        from .control_bench import bench_control
        res = bench_control(Path(args.out), args.bench_file, args.tracking, args.paper, args.only, not args.quiet,
                            args.compensated, tuple(args.worlds))
        print(Path(args.out, "results.md").read_text())
        print(f"results.json, results.md and plots in {args.out}/", file=sys.stderr)
        return 0
    elif args.bench_cmd == "bag":
        res = bench.bench_bag(args.messages)
        bench.print_bag(res)
    elif args.bench_cmd == "ros":
        res = bench.bench_ros(args.samples, not args.no_mission)
        bench.print_ros(res)
    else:
        res = bench.bench_sim(args.seconds)
        bench.print_sim(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadfly", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    pf = sub.add_parser("fly", help="fly the standard mission: sim and controller as ROS 2 processes over DDS")
    pf.add_argument("--out", required=True, help="output directory: summary.json, plots, node logs")
    pf.add_argument("--sim", action="append", help="params file(s) of quad_sim (default: "
                    "config/paper_vehicle.yaml + config/sim_flight.yaml); repeat for several")
    pf.add_argument("--controller", action="append", help="params file(s) of sosm_controller "
                    "(default: config/controller_flight_75hz.yaml); repeat for several")
    pf.add_argument("--mission", help="params file with the quadfly_mission section (default config/mission.yaml)")
    pf.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID for the flight (default: a free one "
                    "of 1-101 leased host-wide; $ROS_DOMAIN_ID is never inherited)")
    pf.add_argument("--timeout", type=float, default=600.0, help="wall-time limit of the mission [s]")
    pf.add_argument("--quiet", action="store_true")
    pf.add_argument("--no-record", action="store_true", help="do not record the flight into DIR/bag")
    pf.add_argument("--recorder", action="append", help="params file(s) of quad_recorder (default "
                                                        "config/recorder.yaml; bag_path is DIR/bag)")
    h = pf.add_argument_group("hardware in the loop (--hil): controller -> bridge -> MAVLink -> onboard stage -> sim")
    h.add_argument("--hil", action="store_true", help="fly through the bridge, a real MAVLink link and the emulated "
                   "onboard PWM stage (the sim in real time)")
    h.add_argument("--link", choices=("udp", "serial"), default="udp", help="udp, or a pty serial pair via the shaper")
    h.add_argument("--baud", type=int, default=57600, help="serial: baud rate the shaper imposes")
    # the link defaults are a realistic radio (fly.HilSpec): 0.020 + [0, 0.010] s one way, 1 % loss
    h.add_argument("--loss", type=float, help="shaper: probability a frame is lost (default 0.01)")
    h.add_argument("--latency", type=float, help="shaper: one-way latency [s] (default 0.020: with the jitter, the "
                   "25 ± 5 ms of a SiK/XBee radio at 57 600 baud)")
    h.add_argument("--jitter", type=float, help="shaper: extra latency in [0, jitter] [s] (default 0.010)")
    h.add_argument("--corruption", type=float, default=0.0, help="shaper: probability a frame has a bit flipped")
    h.add_argument("--garbage", type=float, default=0.0, help="shaper: garbage bursts per second")
    h.add_argument("--no-shaper", action="store_true", help="udp: bridge straight to the stage")
    h.add_argument("--bridge", action="append", help="params file(s) of quad_bridge (default config/bridge.yaml)")
    h.add_argument("--encoding", choices=("pwm", "actuator_controls"), default="pwm")
    h.add_argument("--key-file", help="signing key file (default: a new one in the output directory)")
    pf.set_defaults(func=_fly)

    pk = sub.add_parser("keygen", help="write a new 32-byte MAVLink 2 signing key file (mode 600)")
    pk.add_argument("file")
    pk.set_defaults(func=_keygen)

    pg = sub.add_parser("gains", help="gain-set tools")
    gsub = pg.add_subparsers(dest="gains_cmd", required=True)
    s = gsub.add_parser("check", help="stability margins of a gain set sampled at a rate, with latency, radio latency "
                        "and motor lag (and the file's delay compensation)")
    s.add_argument("--gains", help="params file with the sosm_controller gains (paper mode)")
    s.add_argument("--controller", help="a whole sosm_controller params file: checked in its mode (paper or tracking)")
    s.add_argument("--rate", type=float, required=True, help="controller rate [Hz]")
    s.add_argument("--latency", type=float, default=0.0, help="motion-capture latency [s]")
    s.add_argument("--link-latency", type=float, default=0.0, help="radio latency, controller to vehicle, one way [s] "
                   "(a compensated tracking file keeps its own configured delays: the delay margin is beyond both)")
    s.add_argument("--motor-lag", type=float, default=0.0, help="motor time constant [s]")
    s.add_argument("--vehicle", help="params file with the vehicle (default config/paper_vehicle.yaml)")
    s.add_argument("--sim", help="params file with the motor geometry (default config/sim_flight.yaml)")
    s.add_argument("--json", help="also write the result to this file")
    s.set_defaults(func=_gains)

    pp = sub.add_parser("paper", help="reproduce the paper's simulations (Sec. III)")
    psub = pp.add_subparsers(dest="paper_cmd", required=True)
    for name, text in (("regulation", "Sec. III-B: regulation to (0.1, 0.1, 0.5) m at 1 kHz"),
                       ("loop", "Sec. III-C: rise to 10 m, 4 loops at 5 Hz, recover at 6 m")):
        s = psub.add_parser(name, help=text)
        s.set_defaults(func=_paper, scenario_name=name)
        s.add_argument("--out", required=True, help="output directory for figures and metrics.json")
        s.add_argument("--vehicle", help="params file with the quad_sim section (default config/paper_vehicle.yaml)")
        s.add_argument("--gains", help="params file with the sosm_controller section "
                                       "(default config/paper_gains_1khz.yaml)")
        s.add_argument("--scenario", help="params file with the quadfly_paper section "
                                          "(default config/paper_scenarios.yaml)")
        s.add_argument("--quiet", action="store_true", help="no progress lines")
    s = psub.add_parser("notes", help="print the measurements behind docs/paper-notes.md")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_notes)

    pb = sub.add_parser("bench", help="benchmarks (speed; not tests)")
    bsub = pb.add_subparsers(dest="bench_cmd", required=True)
    s = bsub.add_parser("sim", help="simulated s per wall s of the 1 kHz loop, µs per controller step")
    s.add_argument("--seconds", type=float, default=20.0, help="simulated seconds (default 20)")
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    s = bsub.add_parser("bridge", help="command-in to bytes-on-the-wire latency of the bridge; link budget")
    s.add_argument("--commands", type=int, default=5000)
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    s = bsub.add_parser("control", help="tracking quality: SOSM (paper, tracking), Lee SE(3), cascaded PID, with and "
                        "without delay compensation, in the realistic world (radio) and the 10 ms one")
    s.add_argument("--out", required=True, help="output directory: results.json, results.md, plots")
    s.add_argument("--bench-file", help="scenarios and baseline gains (default config/control_bench.yaml)")
    s.add_argument("--tracking", help="tracking-mode controller file (default config/controller_tracking_75hz.yaml)")
    s.add_argument("--paper", help="paper-mode controller file (default config/controller_flight_75hz.yaml)")
    s.add_argument("--compensated", help="tracking-mode file with delay compensation, whose predictor the compensated "
                   "baselines share (default config/controller_tracking_75hz_radio.yaml)")
    s.add_argument("--worlds", nargs="+", choices=("realistic", "ideal_10ms"), default=["realistic", "ideal_10ms"],
                   help="worlds to fly (default both)")
    s.add_argument("--only", nargs="+", help="scenarios whose name contains one of these")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_bench)
    s = bsub.add_parser("bag", help="bag writer throughput per storage; read and salvage speed")
    s.add_argument("--messages", type=int, default=50000)
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    s = bsub.add_parser("ros", help="pose->command latency through the controller node; lockstep mission speed")
    s.add_argument("--samples", type=int, default=1500, help="latency samples at 75 Hz (default 1500, 20 s)")
    s.add_argument("--no-mission", action="store_true", help="skip the lockstep mission")
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    from quad_flight_data.cli import add_commands as add_bag_commands
    add_bag_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "bag_cmd", None):
        from quad_flight_data.cli import run
        return run(args)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"quadfly: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadfly: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
