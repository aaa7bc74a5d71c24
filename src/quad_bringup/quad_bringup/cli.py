"""``quadfly``: the suite's command line.

    quadfly fly --out DIR                 sim + controller nodes over DDS, the standard mission
    quadfly gains check                   stability margins of a gain set at a rate/latency/lag
    quadfly gains certify                 Monte Carlo certification of a controller file (batched engine)
    quadfly paper regulation --out DIR    Sec. III-B, figures + metrics.json
    quadfly paper loop --out DIR          Sec. III-C, figures + metrics.json
    quadfly paper notes                   the measurements quoted in docs/paper-notes.md
    quadfly bench sim                     speed of the 1 kHz closed loop, each core step, the batched engine
    quadfly bench core                    the controller core's cost per pose (µs, callgrind instructions)
    quadfly keygen FILE                   a new MAVLink 2 signing key (refuses to overwrite)
    quadfly calibrate thrust STAND.csv    the bridge's thrust map from thrust-stand data
    quadfly motor-test --motor N ...      one motor at a time, props off, through the link and stage
    quadfly firmware install --port P     the stage firmware, config and key onto a board (mpremote)
    quadfly link probe                    the radio's round trip and loss (TIMESYNC), the gains check line
    quadfly flight --real ...             a real flight: controller + bridge + recorder, preflight, console
    quadfly teleop                        the operator console: state, link health, arm/take-off/land/hold/kill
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
    # Tracking mode, what a real flight uses: it holds position under calibration error (paper mode, for
    # reproducing the paper, has no integral: 11 cm off in HIL from a 1 % thrust-map error). Through the
    # bridge and a radio (HIL), its delay-compensated set: the 10 ms set keeps a damping ratio of 0.02
    # behind 25 ms more, and the compensated one takes the bridge's measured latency.
    ctrl_files = args.controller or [d / ("controller_tracking_75hz_radio.yaml" if args.hil
                                          else "controller_tracking_75hz.yaml")]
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
    write_key_file(args.file, force=args.force)
    print(f"wrote {args.file} (mode 600: 64 hex characters, a 32-byte key); give the same file to quad_bridge "
          f"(link.key_file) and to the vehicle's stage (quadfly firmware install --key)", file=sys.stderr)
    return 0


def _tools_params(cls, section: str, path):
    from quad_common.config import from_params
    from quad_common.params_file import node_params
    from . import config
    path = path or config.config_dir() / "vehicle_tools.yaml"
    return from_params(cls, node_params(path, section), source=f"{path} [{section}]")


def _bridge_files(args):
    from . import config
    return list(args.bridge or [config.config_dir() / "bridge.yaml"])


def _calibrate(args) -> int:
    from .calibration import CalibrationParams, calibrate
    p = _tools_params(CalibrationParams, "quadfly_calibrate", args.settings)
    s = calibrate(Path(args.csv), Path(args.out), p, _bridge_files(args))
    for m, r in s["motors"].items():
        print(f"motor {m}: dead band {r['deadband_us']:g} µs, f = {r['c_n']:.4f} + {r['b_n']:.4f} x + {r['a_n']:.4f} x², "
              f"{r['points']} readings, RMS residual {1e3 * r['rms_residual_n']:.1f} mN, "
              f"max {1e3 * r['max_abs_residual_n']:.1f} mN")
    print(f"voltage: V_ref {s['voltage_ref_v']:.2f} V, k = {s['voltage_exponent']:.3f} "
          f"({'fitted' if s['voltage_exponent_fitted'] else 'from the bridge file'})")
    print(f"thrust_map.yaml (the bridge's params section), fit.json, residuals.csv, thrust_fit.png in {args.out}/",
          file=sys.stderr)
    return 0


def _motor_test(args) -> int:
    from quad_bridge.bridge import Bridge
    from quad_bridge.bridge_node import open_endpoint
    from . import config, motor_test
    p = _tools_params(motor_test.MotorTestParams, "quadfly_motor_test", args.settings)
    bp = config.load_bridge(_bridge_files(args))
    over = {}
    if args.key_file:
        over["key_file"] = args.key_file
    import dataclasses
    bp = dataclasses.replace(bp, link=dataclasses.replace(bp.link, **over))

    def confirm() -> bool:
        if args.yes:
            return True
        print("PROPELLERS OFF? The motors will spin. Type 'yes' to go on: ", end="", file=sys.stderr, flush=True)
        return sys.stdin.readline().strip() == "yes"
    ep = open_endpoint(bp.link)
    try:
        rep = motor_test.run(Bridge(bp, ep), p, args.motor, args.pulse, args.seconds, confirm,
                             log=lambda s: print(s, file=sys.stderr))
    finally:
        ep.transport.close()
    for m, r in rep["motors"].items():
        print(f"motor {m}: {'the stage output the pulse on that motor only' if r['confirmed'] else 'NOT confirmed by the stage'}"
              f" (its outputs seen: {r['stage_outputs_us']})")
    print("disarmed" if rep["disarmed"] else "DISARM not acknowledged: check the stage")
    return 0 if rep["disarmed"] and all(r["confirmed"] for r in rep["motors"].values()) else 1


def _bridge_with(args, serial_port: str | None, key_file: str | None):
    """The bridge's params (its files) with the serial device and key of the command line."""
    import dataclasses
    from . import config
    bp = config.load_bridge(_bridge_files(args))
    over = {}
    if serial_port:
        over.update(transport="serial", serial_device=serial_port)
    if key_file:
        over["key_file"] = key_file
    return dataclasses.replace(bp, link=dataclasses.replace(bp.link, **over))


def _link_probe(args) -> int:
    from quad_bridge.bridge_node import open_endpoint
    from . import config, link_probe
    p = _tools_params(link_probe.LinkProbeParams, "quadfly_link_probe", args.settings)
    if args.count is not None:
        import dataclasses
        p = dataclasses.replace(p, count=args.count)
    bp = _bridge_with(args, args.serial_port, args.key_file)
    where = bp.link.udp_remote if bp.link.transport == "udp" else f"{bp.link.serial_device} @ {bp.link.baud}"
    print(f"link probe: {p.count} TIMESYNC over {bp.link.transport} {where}, {p.interval_s:g} s apart", file=sys.stderr)
    ep = open_endpoint(bp.link)
    try:
        res = link_probe.probe(ep, p, progress=lambda i, st: print(
            f"  {i}/{p.count}: {st.answered} answered, {st.lost} lost", file=sys.stderr, flush=True))
    finally:
        ep.transport.close()
    ctrl = args.controller or str(config.config_dir().relative_to(config.config_dir().parent) /
                                  "controller_tracking_75hz_radio.yaml")
    print(link_probe.report(res, p, ctrl))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0 if res["answered"] else 1


def _flight(args) -> int:
    from . import config, real_flight, teleop
    if not args.real:
        raise ConfigError("flight: only --real exists (a simulated flight is `quadfly fly`)")
    d = config.config_dir()
    fp = _tools_params(real_flight.FlightParams, "quadfly_flight", args.settings or d / "real_flight.yaml")
    tp = _tools_params(teleop.TeleopParams, "quadfly_teleop", None)
    return real_flight.flight(Path(args.out), args.rigid_body, args.serial_port, Path(args.key),
                              args.controller or [d / "controller_tracking_75hz_radio.yaml"], _bridge_files(args),
                              args.recorder or [d / "recorder.yaml"], fp, tp, args.domain_id,
                              console=not args.no_console)


def _teleop(args) -> int:
    from . import teleop
    from .bringup_node import OperatorNode, ros_init, ros_shutdown
    tp = _tools_params(teleop.TeleopParams, "quadfly_teleop", args.settings)
    ros_init()
    node = OperatorNode(args.rigid_body)
    try:
        teleop.Console(node, tp).run()
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        ros_shutdown()
    return 0


def _firmware(args) -> int:
    import subprocess
    import tempfile
    from . import config, firmware_install as fi
    board = fi.load_board_params(args.stage or config.config_dir() / "pwm_stage.yaml")
    fi.check_pairing(board, config.load_bridge(_bridge_files(args)))
    staging = Path(args.staging) if args.staging else Path(tempfile.mkdtemp(prefix="pwm_stage_"))
    files = fi.prepare(staging, board, Path(args.key) if args.key else None)
    argv = fi.mpremote_argv(args.mpremote or fi.find_mpremote(), args.port, files)
    print(" ".join(argv))
    if args.dry_run:
        print(f"dry run: nothing sent; the files are in {staging}/", file=sys.stderr)
        return 0
    r = subprocess.run(argv)
    if r.returncode != 0:
        print(f"quadfly: mpremote failed (exit {r.returncode}); is the board on {args.port} running MicroPython?",
              file=sys.stderr)
        return 1
    print(f"installed {len(files)} files on {args.port}; the board has restarted into the stage", file=sys.stderr)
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


def _certify(args) -> int:
    from . import certify
    setup = certify.Setup.load(args.controller, args.sim, args.certify, args.law)
    out = Path(args.out)
    if args.replay is not None:
        e = certify.replay(setup, args.replay, out)
        print(json.dumps(e, indent=1))
        print(f"flight.json, trajectory.png, sim.yaml and controller.yaml in {out}/replay-{args.replay}/; fly it "
              f"through the nodes with:\n  {e['fly']}", file=sys.stderr)
        return 0 if e["passed"] else 1
    if args.samples is None:
        raise ConfigError("gains certify: give --samples N (or --replay SEED)")
    res = certify.certify(setup, args.samples, out, args.workers, args.scheduler, not args.quiet)
    certify.main_print(res)
    r = res["run"]
    print(f"{args.samples} flights in {r['fly_s']:.1f} s on {r['engine']} ({r['workers']} workers), "
          f"{r['wall_s']:.1f} s in all; results.json, results.md and plots in {out}/", file=sys.stderr)
    return 0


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
    elif args.bench_cmd == "stage":
        from .stage_bench import bench_stage, print_stage
        res = bench_stage(args.cost_us_per_byte)
        print_stage(res)
    elif args.bench_cmd == "bag":
        res = bench.bench_bag(args.messages)
        bench.print_bag(res)
    elif args.bench_cmd == "core":
        from .core_bench import bench_core, print_core
        res = bench_core(tuple(args.files), args.repeats, args.callgrind, not args.quiet)
        print_core(res)
    elif args.bench_cmd == "ros":
        res = bench.bench_ros(args.samples, not args.no_mission, args.probe)
        bench.print_ros(res)
    else:
        res = bench.bench_sim(args.seconds, not args.no_batch, not args.quiet)
        bench.print_sim(res)
        if args.out and "batched_vehicle_steps_per_s" in res:
            bench.plot_batch(res, Path(args.out) / "scaling.png")
            print(f"scaling.png in {args.out}/", file=sys.stderr)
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
    pf.add_argument("--controller", action="append", help="params file(s) of sosm_controller (default: "
                    "config/controller_tracking_75hz.yaml, tracking mode as on a real vehicle; with --hil its delay-compensated "
                    "set config/controller_tracking_75hz_radio.yaml; the paper's law: "
                    "config/controller_flight_75hz.yaml); repeat for several")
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

    pk = sub.add_parser("keygen", help="write a new MAVLink 2 signing key file: 64 hex characters (32 bytes), mode 600")
    pk.add_argument("file")
    pk.add_argument("--force", action="store_true", help="replace an existing key file (the vehicle keeps the old "
                                                         "one until it is installed again)")
    pk.set_defaults(func=_keygen)

    pc = sub.add_parser("calibrate", help="vehicle calibration from bench data")
    csub = pc.add_subparsers(dest="calibrate_cmd", required=True)
    s = csub.add_parser("thrust", help="fit the thrust map (pulse -> thrust, voltage, yaw moment) to thrust-stand data")
    s.add_argument("csv", help="stand readings: motor,pulse_us,thrust_n[,torque_nm][,voltage_v] (docs/onboard-stage.md)")
    s.add_argument("--out", required=True, help="output directory: thrust_map.yaml, fit.json, residuals.csv, plot")
    s.add_argument("--bridge", action="append", help="the bridge's params file(s) (default config/bridge.yaml)")
    s.add_argument("--settings", help="params file with quadfly_calibrate (default config/vehicle_tools.yaml)")
    s.set_defaults(func=_calibrate)

    pm = sub.add_parser("motor-test", help="props off: one motor at a time at a low pulse, through the link and stage")
    pm.add_argument("--motor", type=int, nargs="+", required=True, help="motor(s) 1-4, in this order")
    pm.add_argument("--pulse", type=float, required=True, help="pulse [µs], at most quadfly_motor_test.max_pulse_us")
    pm.add_argument("--seconds", type=float, required=True, help="time each motor spins [s]")
    pm.add_argument("--yes", action="store_true", help="do not ask for confirmation (props are off)")
    pm.add_argument("--bridge", action="append", help="the bridge's params file(s) (default config/bridge.yaml)")
    pm.add_argument("--key-file", help="signing key (default: the bridge file's link.key_file)")
    pm.add_argument("--settings", help="params file with quadfly_motor_test (default config/vehicle_tools.yaml)")
    pm.set_defaults(func=_motor_test)

    pw = sub.add_parser("firmware", help="the onboard stage's firmware")
    wsub = pw.add_subparsers(dest="firmware_cmd", required=True)
    s = wsub.add_parser("install", help="copy the stage firmware, its config and the key to a board (mpremote)")
    s.add_argument("--port", required=True, help="the board's serial port, e.g. /dev/ttyACM0")
    s.add_argument("--key", help="the signing key file (the bridge's link.key_file)")
    s.add_argument("--stage", help="params file with the pwm_stage section (default config/pwm_stage.yaml)")
    s.add_argument("--bridge", action="append", help="the bridge's params file(s), to check the pairing")
    s.add_argument("--staging", help="where to write stage_config.json and the key copy (default: a temp dir)")
    s.add_argument("--mpremote", help="the mpremote executable (default: the venv's)")
    s.add_argument("--dry-run", action="store_true", help="print the mpremote command; send nothing")
    s.set_defaults(func=_firmware)

    pr = sub.add_parser("flight", help="a real flight: controller + bridge + recorder on the real-flight domain, "
                                       "the preflight report, then the operator console")
    pr.add_argument("--real", action="store_true", required=True, help="fly the real vehicle")
    pr.add_argument("--rigid-body", required=True, help="the motion-capture rigid body (/vrpn_mocap/NAME/pose)")
    pr.add_argument("--serial-port", required=True, help="the radio's serial device, e.g. /dev/ttyUSB0")
    pr.add_argument("--key", required=True, help="the signing key file paired with the vehicle (mode 600)")
    pr.add_argument("--out", required=True, help="flight folder: preflight report, bag, logs")
    pr.add_argument("--controller", action="append", help="params file(s) of sosm_controller (default "
                    "config/controller_tracking_75hz_radio.yaml: tracking mode compensating the radio's measured latency)")
    pr.add_argument("--bridge", action="append", help="params file(s) of quad_bridge (default config/bridge.yaml)")
    pr.add_argument("--recorder", action="append", help="params file(s) of quad_recorder (default config/recorder.yaml)")
    pr.add_argument("--domain-id", type=int, help="the real-flight domain (default $ROS_DOMAIN_ID, else 0)")
    pr.add_argument("--settings", help="params file with quadfly_flight (default config/real_flight.yaml)")
    pr.add_argument("--no-console", action="store_true", help="after the preflight, keep the nodes up without the "
                    "console (run `quadfly teleop` elsewhere)")
    pr.set_defaults(func=_flight)

    pt = sub.add_parser("teleop", help="the operator console: state, mocap age, link health, position; keys for "
                                       "arm, take-off, land, hold, and a kill that works without the controller")
    pt.add_argument("--rigid-body", required=True, help="the motion-capture rigid body")
    pt.add_argument("--settings", help="params file with quadfly_teleop (default config/vehicle_tools.yaml)")
    pt.set_defaults(func=_teleop)

    pl = sub.add_parser("link", help="the vehicle link")
    lsub = pl.add_subparsers(dest="link_cmd", required=True)
    s = lsub.add_parser("probe", help="round trip and loss of the link (MAVLink TIMESYNC to the stage), the bridge "
                                      "not running; prints the gains check line at the measured latency")
    s.add_argument("--bridge", action="append", help="the bridge's params file(s) (default config/bridge.yaml)")
    s.add_argument("--serial-port", help="the radio's device (default: the bridge file's link)")
    s.add_argument("--key-file", help="signing key (default: the bridge file's link.key_file)")
    s.add_argument("--count", type=int, help="exchanges (default: quadfly_link_probe.count)")
    s.add_argument("--controller", help="the controller file for the gains check line "
                                        "(default config/controller_tracking_75hz_radio.yaml)")
    s.add_argument("--settings", help="params file with quadfly_link_probe (default config/vehicle_tools.yaml)")
    s.add_argument("--json", help="also write the result (every RTT) to this file")
    s.set_defaults(func=_link_probe)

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

    s = gsub.add_parser("certify", help="Monte Carlo certification on the batched engine: N flights with the vehicle, "
                        "motors and motion capture drawn from config/certify.yaml")
    s.add_argument("--controller", required=True, help="the controller file: a sosm_controller file (its mode), or a "
                   "file with a lee_se3 / cascaded_pid section (config/control_bench.yaml, with --law)")
    s.add_argument("--law", choices=("auto", "sosm", "lee_se3", "cascaded_pid"), default="auto",
                   help="which section of --controller (auto: the only one there)")
    s.add_argument("--samples", type=int, help="number of flights (seeds first_seed .. first_seed + N - 1)")
    s.add_argument("--out", required=True, help="output directory: results.json, results.md, plots")
    s.add_argument("--certify", help="scenarios and distributions (default config/certify.yaml)")
    s.add_argument("--sim", action="append", help="params file(s) of quad_sim: the world around the draws "
                   "(default config/paper_vehicle.yaml + config/sim_flight.yaml)")
    s.add_argument("--workers", type=int, help="local process pool size (default: the number of cores; 1: this "
                   "process)")
    s.add_argument("--scheduler", help="fly on a Dask distributed cluster: the scheduler's address (tcp://host:port)")
    s.add_argument("--replay", type=int, metavar="SEED", help="fly one flight alone; writes its params files for "
                   "quadfly fly")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_certify)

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
    s = bsub.add_parser("sim", help="simulated s per wall s of the 1 kHz loop, µs per core step; the batched "
                        "engine's vehicle-steps per s for N = 1 ... 10 000")
    s.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of the scalar loop (default 20)")
    s.add_argument("--no-batch", action="store_true", help="only the scalar cores, not the batched engine")
    s.add_argument("--out", help="write the batched engine's scaling curve (scaling.png) into this directory")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    s = bsub.add_parser("bridge", help="command-in to bytes-on-the-wire latency of the bridge; link budget")
    s.add_argument("--commands", type=int, default=5000)
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    s = bsub.add_parser("stage", help="the stage firmware under attack: motors-off time under a flood, frames lost to "
                        "one bad header; its step time under CPython")
    s.add_argument("--cost-us-per-byte", type=float, default=10.0, help="parse cost charged on the stage's clock "
                   "[µs/B] (MicroPython on an RP2040: a few µs; 10 is pessimistic)")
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
    s = bsub.add_parser("core", help="the controller core's cost per 75 Hz pose (FlightCore on recorded inputs): "
                        "CPU µs per pose, with --callgrind instructions per pose")
    from .core_bench import CORE_FILES
    s.add_argument("--files", nargs="+", default=list(CORE_FILES), help="controller files in config/ (default: "
                   + ", ".join(CORE_FILES) + "), each with config/controller_sim.yaml")
    s.add_argument("--repeats", type=int, default=7, help="replays per file; the median is reported (default 7)")
    s.add_argument("--callgrind", action="store_true", help="also count instructions per pose with valgrind's "
                   "callgrind (two runs per file, ~1-3 min each)")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    s = bsub.add_parser("ros", help="pose->command latency through the controller node; lockstep mission speed")
    s.add_argument("--samples", type=int, default=1500, help="latency samples at 75 Hz (default 1500, 20 s)")
    s.add_argument("--no-mission", action="store_true", help="skip the lockstep mission")
    s.add_argument("--probe", choices=("both", "lean", "executor"), default="both",
                   help="lean: the probe takes the commands on its own thread (latency_*); executor: through its "
                        "executor, as before 2026-12-22 (executor_probe_latency_*); both (default), one after the other")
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
