"""Speed benchmarks (`quadfly bench ...`). Timings live here, never in tests."""
from __future__ import annotations

import math
import platform
import sys
import time
from pathlib import Path

from quad_sim_node.rigid_body import PlantState, RigidBodyPlant
from quad_sosm_control import frames
from quad_sosm_control.references import HoldReference
from quad_sosm_control.sosm import SosmController

from .offline import measurement_from_plant, run_closed_loop
from .paper import PaperSetup


def _per_call_us(fn, n: int, repeat: int = 5) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


BATCH_SIZES = (1, 100, 1000, 10000)


def _bench_world():
    """The world of `quadfly bench control` (what a campaign flies), its controllers and scenario settings."""
    import dataclasses

    from . import config
    from .control_bench import controllers, load, world_link
    d = config.config_dir()
    b, world = load(d / "control_bench.yaml", d)
    world = dataclasses.replace(world, command_timeout_s=b.hold_command_timeout_s)
    # the ideal_10ms world's (no radio); the delay-compensated ones have no kernel
    cs = controllers(d / "control_bench.yaml", d / "controller_tracking_75hz.yaml", d / "controller_flight_75hz.yaml",
                     d / "controller_tracking_75hz_radio.yaml", world_link(b, "ideal_10ms").latency_s)
    return b, world, {n: c for n, c in cs.items() if not n.endswith("_pred")}


def _batch(ctrl, world, scenario, n: int):
    import dataclasses

    from quad_batch.engine import pack
    from quad_batch.spec import FlightSpec, nominal_mixer
    return pack([FlightSpec(ctrl, dataclasses.replace(world, mocap=dataclasses.replace(world.mocap, seed=i)), scenario,
                            nominal_mixer(world)) for i in range(1, n + 1)])


def _timed_batch(batch) -> tuple[float, float]:
    """(vehicle-steps per second, wall s) of flying the batch in this process, best of 3 for small ones.
    The second is this process's CPU second: on an idle core the wall second, and on a shared machine
    (this VM runs several engineers' suites at once) the figure that does not depend on their load."""
    from quad_batch import kernel as K
    from quad_batch.engine import fly_batch
    best, wall = math.inf, math.inf
    for _ in range(3 if batch.plant_steps < 2e6 else 1):
        t0, c0 = time.perf_counter(), time.process_time()
        m, _ = fly_batch(batch)
        best = min(best, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - t0)
    return float(m[:, K.M_STEPS].sum()) / best, wall


def bench_batch(sizes=BATCH_SIZES, steps_per_size: float = 1e7, progress: bool = True) -> dict:
    """The batched engine, one process (one core): N vehicles of the control bench's world (75 Hz mocap
    with latency, noise, 30 ms motors, priority mixer) flying the 0.3 Hz circle in tracking mode at
    1 kHz RK4, N = 1 ... 10 000 (flight length ~ steps_per_size / N, 1-10 s); each law at N = 1000; the
    one-vehicle closed loop of `closed_loop_1khz_sim_s_per_wall_s` (paper mode at 1 kHz with the paper's
    gains and mocap at 1 kHz); and the numpy-vectorised plant + motors alone for the same N."""
    import dataclasses

    import numpy as np

    from quad_batch.engine import warm_up
    from quad_batch.numpy_plant import NumpyPlants
    from quad_batch.spec import ScenarioSpec
    from quad_sosm_control.baselines import PaperSosm
    from quad_sosm_control.trajectories import Circle, Step

    from . import config

    def say(msg):
        if progress:
            print(f"[bench sim] {msg}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    warm_up()
    say(f"kernel ready in {time.perf_counter() - t0:.1f} s (compiled, or loaded from numba's cache)")
    b, world, ctrls = _bench_world()
    s0 = tuple(b.start_enu_m)
    r = b.circle_radius_m

    def circle(seconds):
        return ScenarioSpec("circle_0.3hz", Circle((s0[0] - r, s0[1], s0[2]), r, 0.3, 1 / 0.3), 1.0, seconds - 1.0,
                            1 / 0.3, b.crash_error_m)
    res: dict = {"batched_vehicle_steps_per_s": {}, "batched_ns_per_vehicle_step": {},
                 "numpy_plant_vehicle_steps_per_s": {}, "batched_vehicle_steps_per_s_by_law_n1000": {}}
    for n in sizes:
        seconds = min(10.0, max(2.0, steps_per_size / n / 1000.0))
        rate, wall = _timed_batch(_batch(ctrls["sosm_tracking"], world, circle(seconds), n))
        res["batched_vehicle_steps_per_s"][str(n)] = rate
        res["batched_ns_per_vehicle_step"][str(n)] = 1e9 / rate
        say(f"N = {n:6d}, {seconds:.0f} s flights: {rate:.3g} vehicle-steps/s ({wall:.2f} s wall)")
    for name, c in ctrls.items():
        rate, _ = _timed_batch(_batch(c, world, circle(10.0), 1000))
        res["batched_vehicle_steps_per_s_by_law_n1000"][name] = rate
        say(f"N = 1000, {name}: {rate:.3g} vehicle-steps/s")
    d = config.config_dir()
    # the paper's regulation step (0.1, 0.1, 0.5) m from a hover, its gains need 1 kHz and no actuator lag
    paper_world = dataclasses.replace(world, mocap=dataclasses.replace(world.mocap, rate_hz=1000.0, latency_s=0.0,
                                                                       jitter_s=0.0),
                                      motors=dataclasses.replace(world.motors, time_constant_s=0.0))
    reg = ScenarioSpec("step", Step(s0, (0.1, 0.1, 0.5)), 0.0, 20.0, 0.0, b.crash_error_m)
    one = _batch(PaperSosm(config.load_gains(d / "paper_gains_1khz.yaml")), paper_world, reg, 1)
    rate, wall = _timed_batch(one)
    res["closed_loop_1khz_sim_s_per_wall_s"] = rate / 1000.0          # 1000 plant steps per simulated s
    say(f"one vehicle, paper mode at 1 kHz: {rate / 1000.0:.0f} simulated s per CPU s ({20.0 / wall:.0f} per wall s)")
    m = world.motors
    k = 1.0 - math.exp(-world.plant_dt_s / m.time_constant_s)
    for n in sizes:
        plants = NumpyPlants([world.vehicle.mass_kg] * n, [world.vehicle.inertia] * n, [m.allocation()] * n,
                             [k] * n, world.vehicle.gravity_mps2, world.plant_dt_s)
        cmd = np.full((4, n), world.vehicle.mass_kg * world.vehicle.gravity_mps2 / 4 * 1.01)
        steps = max(20, int(min(2000, 2e6 / n)))
        c1 = time.process_time()
        for _ in range(steps):
            plants.step(cmd)
        rate = n * steps / (time.process_time() - c1)
        res["numpy_plant_vehicle_steps_per_s"][str(n)] = rate
        say(f"numpy plant + motors only, N = {n:6d}: {rate:.3g} vehicle-steps/s")
    return res


def plot_batch(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = [int(k) for k in res["batched_vehicle_steps_per_s"]]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    a1.loglog(n, list(res["batched_vehicle_steps_per_s"].values()), "o-", label="batched engine (numba): plant + "
              "motors + mocap + tracking SOSM")
    a1.loglog(n, list(res["numpy_plant_vehicle_steps_per_s"].values()), "s--", label="numpy vectorised: plant + motors only")
    a1.axhline(3e6, color="k", lw=0.8, ls=":", label="target at N = 1000: 3e6")
    a1.set_xlabel("vehicles N")
    a1.set_ylabel("vehicle-steps per CPU s (one core)")
    a1.grid(alpha=0.3, which="both")
    a1.legend(fontsize=8)
    a2.semilogx(n, list(res["batched_ns_per_vehicle_step"].values()), "o-")
    a2.set_ylim(bottom=0)
    a2.set_xlabel("vehicles N")
    a2.set_ylabel("ns per vehicle-step")
    a2.set_title("1 ms RK4 step + motors + mocap, controller at 75 Hz", fontsize=9)
    a2.grid(alpha=0.3, which="both")
    fig.suptitle(f"quadfly bench sim: scaling of the batched engine ({res.get('machine', '')}, one process)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bench_sim(sim_seconds: float = 20.0, batch: bool = True, progress: bool = True) -> dict:
    """The scalar 1 kHz closed loop (plant + controller + frame conversions + logging) of the paper's
    regulation and each core's step on its own; then the batched engine (``bench_batch``)."""
    setup = PaperSetup.load()
    veh, dt = setup.sim.vehicle, setup.sim.plant_dt_s
    ref = HoldReference(frames.vec_i_from_enu(setup.scenarios.regulation.target_enu_m))
    tr = run_closed_loop(veh, setup.gains, ref.at, sim_seconds, dt, 1000.0, PlantState.at_rest())
    loop_rate = tr.t_s[-1] / tr.wall_s

    ctrl = SosmController(setup.gains)
    # High above the ground so that every timed step integrates (no ground contact).
    plant = RigidBodyPlant(veh, dt, PlantState((0.0, 0.0, 1e6), (0.1, -0.2, 0.0),
                                                (0.99, 0.05, -0.1, 0.05), (0.3, -0.2, 0.1)))
    meas = measurement_from_plant(plant.state)
    r = ref.at(0.0)
    ctrl_us = _per_call_us(lambda: ctrl.step(meas, r, 0.001), 20000)
    plant_us = _per_call_us(lambda: plant.step(4.2, (0.001, -0.002, 0.0005)), 20000)
    res = {"python": platform.python_version(), "machine": platform.machine(),
           "scalar_closed_loop_1khz_sim_s_per_wall_s": loop_rate, "controller_step_us": ctrl_us,
           "plant_rk4_step_us": plant_us, "sim_seconds": float(tr.t_s[-1])}
    if batch:
        res.update(bench_batch(progress=progress))
    return res


def print_sim(res: dict) -> None:
    print(f"quadfly bench sim  (Python {res['python']}, {res['machine']})")
    print(f"  scalar cores, closed loop at 1 kHz, {res['sim_seconds']:.0f} s simulated: "
          f"{res['scalar_closed_loop_1khz_sim_s_per_wall_s']:.1f} simulated s per wall s")
    print(f"  controller step (eqs. 7-20, 38, 44): {res['controller_step_us']:.2f} µs")
    print(f"  plant RK4 step (1 ms):               {res['plant_rk4_step_us']:.2f} µs")
    if "batched_vehicle_steps_per_s" in res:
        print(f"  batched engine, one vehicle, paper mode at 1 kHz: "
              f"{res['closed_loop_1khz_sim_s_per_wall_s']:.0f} simulated s per (CPU) s")
        print("  batched engine (one core), tracking mode on the 0.3 Hz circle, vehicle-steps per CPU s:")
        for n, v in res["batched_vehicle_steps_per_s"].items():
            print(f"    N = {int(n):6d}: {v:.3g}  ({res['batched_ns_per_vehicle_step'][n]:.0f} ns per vehicle-step); "
                  f"numpy plant + motors alone {res['numpy_plant_vehicle_steps_per_s'][n]:.3g}")
        print("  at N = 1000 per law: " + ", ".join(
            f"{k} {v:.3g}" for k, v in res["batched_vehicle_steps_per_s_by_law_n1000"].items()))


def bench_ros(samples: int = 1500, fly_mission: bool = True, probe_kind: str = "both") -> dict:
    """Pose-to-command latency through a running controller node (over DDS on this host), and the
    speed of the lockstep mission (`quadfly fly`). ``probe_kind``: "lean" (keys latency_*), "executor"
    (executor_probe_latency_*) or "both", one after the other against the same controller."""
    if probe_kind not in ("lean", "executor", "both"):
        raise ValueError(f"bench ros: probe_kind = {probe_kind!r}: expected lean, executor or both")
    import os
    import tempfile


    import numpy as np

    from . import config, fly
    from .processes import NodeSpec, ProcessGroup

    d = config.config_dir()
    env, _lease = fly.ros_env(None, "quadfly bench ros")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    res: dict = {"python": platform.python_version(), "machine": platform.machine(),
                 "load_average_1min": os.getloadavg()[0]}
    from .bringup_node import LatencyProbe, controller_wake_us, ros_init, ros_shutdown
    res.update(controller_wake_us([d / "controller_flight_75hz.yaml", d / "controller_sim.yaml"]))
    with tempfile.TemporaryDirectory() as tmp:
        group = ProcessGroup(Path(tmp) / "logs", env)
        group.start(NodeSpec("sosm_controller", "sosm_controller",
                             [d / "controller_flight_75hz.yaml", d / "controller_sim.yaml"]))
        ros_init()
        try:
            # The lean probe (its own receive thread: the controller's figure, latency_*), then the probe
            # of the rows before 2026-12-22 (its executor's wake-up included, executor_probe_latency_*),
            # against the same controller process.
            for lean, key in ((True, ""), (False, "executor_probe_")):
                if probe_kind not in ("both", "lean" if lean else "executor"):
                    continue
                probe = LatencyProbe("quad", 75.0, lean=lean)
                try:
                    lat = np.array(probe.measure(samples)) * 1e3
                finally:
                    probe.destroy_node()
                res.update({f"{key}latency_samples": int(len(lat)),
                            f"{key}latency_p50_ms": float(np.percentile(lat, 50)),
                            f"{key}latency_p99_ms": float(np.percentile(lat, 99)),
                            f"{key}latency_max_ms": float(lat.max())})
        finally:
            ros_shutdown()
            group.stop_all()
        if fly_mission:
            for record, key in ((False, ""), (True, "recorded_")):
                s = fly.fly(Path(tmp) / f"fly{key}", [d / "paper_vehicle.yaml", d / "sim_flight.yaml"],
                            [d / "controller_flight_75hz.yaml"], d / "mission.yaml", progress=False, record=record)
                res.update({f"{key}mission_result": s["result"], f"{key}mission_sim_s": s["duration_s"],
                            f"{key}mission_wall_s": s["wall_s"],
                            f"{key}lockstep_sim_s_per_wall_s": s["sim_s_per_wall_s"]})
    return res


def print_ros(res: dict) -> None:
    print(f"quadfly bench ros  (Python {res['python']}, {res['machine']})")
    print(f"  load average (1 min) at the start: {res['load_average_1min']:.2f} (a shared host: compare runs back to back)")
    print(f"  one wake-up of sosm_controller: LeanExecutor (the suite's) {res['controller_wake_lean_us']:.0f} us; "
          f"rclpy's SingleThreadedExecutor {res['controller_wake_us']:.0f} us "
          f"({res['controller_waitables']} QoS-event waitables; without them {res['controller_wake_no_waitables_us']:.0f} us)")
    for key, what in (("", "lean probe"), ("executor_probe_", "probe through its executor")):
        if f"{key}latency_samples" in res:
            print(f"  pose -> command_wrench through sosm_controller, 75 Hz, {what}, {res[key + 'latency_samples']} "
                  f"samples: p50 {res[key + 'latency_p50_ms']:.2f} ms, p99 {res[key + 'latency_p99_ms']:.2f} ms, "
                  f"max {res[key + 'latency_max_ms']:.2f} ms")
    for key, what in (("", "lockstep mission"), ("recorded_", "lockstep mission, recorded (quad_recorder)")):
        if f"{key}lockstep_sim_s_per_wall_s" in res:
            print(f"  {what} ({res[key + 'mission_result']}): {res[key + 'mission_sim_s']:.1f} s simulated in "
                  f"{res[key + 'mission_wall_s']:.1f} s wall = {res[key + 'lockstep_sim_s_per_wall_s']:.2f} "
                  "simulated s per wall s")


def bench_bridge(n: int = 5000) -> dict:
    """Command in -> bytes on the wire through the bridge core (mix, thrust map, encode, sign, UDP
    send), and the link budget at 75 Hz on 57 600 baud, with and without signing, both encodings."""
    import dataclasses

    import numpy as np

    from quad_bridge.bridge import Bridge
    from quad_bridge.mavlink_link import Endpoint, UdpTransport

    from . import config

    d = config.config_dir()
    bp = config.load_bridge([d / "bridge.yaml"])
    res: dict = {"python": platform.python_version(), "machine": platform.machine(), "rows": []}
    rx = UdpTransport(("127.0.0.1", 0), None)
    for encoding in ("pwm", "actuator_controls"):
        for signed in (True, False):
            tx = UdpTransport(("127.0.0.1", 0), ("127.0.0.1", rx.local_port))
            ep = Endpoint(tx, 255, 190, bytes(range(32)) if signed else None, 1, require_signed=False)
            b = Bridge(dataclasses.replace(bp, encoding=encoding), ep)
            b.on_flight_state("ARMED", time.time())
            lat = []
            for k in range(n):
                now = time.time()
                t0 = time.perf_counter()
                b.on_command(4.14 + 0.001 * (k % 7), (0.01, -0.02, 0.001), now, now)
                lat.append(time.perf_counter() - t0)
                if k % 200 == 0:
                    rx.read(1 << 20)
            rx.read(1 << 20)
            # What the bridge really sent (targets set), not a hand-built probe.
            frame = ep.stats.frame_bytes["RC_CHANNELS_OVERRIDE" if encoding == "pwm" else "SET_ACTUATOR_CONTROL_TARGET"]
            hb = 21 + (13 if signed else 0)
            lat_us = np.array(lat) * 1e6
            res["rows"].append({"encoding": encoding, "signed": signed, "frame_bytes": frame,
                                "p50_us": float(np.percentile(lat_us, 50)), "p99_us": float(np.percentile(lat_us, 99)),
                                "bytes_per_s_at_75hz": frame * 75 + hb,
                                "utilisation_57600": (frame * 75 + hb) / 5760.0,
                                "utilisation_xbee_zb": (frame * 75 + hb) / 4375.0})
            tx.close()
    rx.close()
    return res


def print_bridge(res: dict) -> None:
    print(f"quadfly bench bridge  (Python {res['python']}, {res['machine']})")
    print(f"  {'encoding':<18} {'signed':>6} {'frame B':>7} {'p50 µs':>7} {'p99 µs':>7} {'B/s @75Hz':>9} "
          f"{'57600 baud':>10} {'XBee ZB':>8}")
    for r in res["rows"]:
        print(f"  {r['encoding']:<18} {str(r['signed']):>6} {r['frame_bytes']:7d} {r['p50_us']:7.1f} {r['p99_us']:7.1f} "
              f"{r['bytes_per_s_at_75hz']:9.0f} {100 * r['utilisation_57600']:9.1f}% {100 * r['utilisation_xbee_zb']:7.1f}%")


def bench_bag(n: int = 50000) -> dict:
    """The bag writer's throughput per storage (PoseStamped-sized CDR, what the recorder writes per
    message), and the speed of reading, salvaging and plotting-input extraction of the result."""
    import tempfile

    from quad_flight_data.bag_format import qos, typestore
    from quad_flight_data.bag_reader import Bag
    from quad_flight_data.bag_writer import BagWriter
    from quad_flight_data.salvage import salvage

    ts = typestore()
    P = ts.types["geometry_msgs/msg/PoseStamped"]
    H, T = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    Pose, Pt, Q = (ts.types[f"geometry_msgs/msg/{x}"] for x in ("Pose", "Point", "Quaternion"))
    data = ts.serialize_cdr(P(H(T(1, 2), "world"), Pose(Pt(1.0, 2.0, 3.0), Q(0.0, 0.0, 0.0, 1.0))),
                            "geometry_msgs/msg/PoseStamped")
    res: dict = {"python": platform.python_version(), "machine": platform.machine(), "messages": n,
                 "message_bytes": len(data)}
    with tempfile.TemporaryDirectory() as tmp:
        for storage, comp in (("mcap", "none"), ("mcap", "zstd"), ("sqlite3", "none")):
            key = f"{storage}_{comp}" if storage == "mcap" else storage
            path = Path(tmp) / key
            t0 = time.perf_counter()
            with BagWriter(path, storage=storage, compression=comp, flush_period_s=0.2) as w:
                w.add_topic("/vrpn_mocap/quad/pose", "geometry_msgs/msg/PoseStamped", [qos(False, False)])
                for i in range(n):
                    w.write(0, 1_000_000_000 + i * 13_333_333, data)
                    if i % 100 == 0:
                        w.poll()
            dt = time.perf_counter() - t0
            size = sum(f.stat().st_size for f in path.iterdir())
            t0 = time.perf_counter()
            with Bag(path) as b:
                count = sum(1 for _ in b.messages())
            rd = time.perf_counter() - t0
            t0 = time.perf_counter()
            salvage(path, Path(tmp) / f"{key}_salvaged")
            sv = time.perf_counter() - t0
            assert count == n
            res[key] = {"write_msgs_per_s": n / dt, "write_us_per_msg": dt / n * 1e6, "bytes": size,
                        "read_msgs_per_s": n / rd, "salvage_msgs_per_s": n / sv}
    return res


def print_bag(res: dict) -> None:
    print(f"quadfly bench bag  (Python {res['python']}, {res['machine']}): {res['messages']} PoseStamped "
          f"({res['message_bytes']} B CDR)")
    for key in ("mcap_none", "mcap_zstd", "sqlite3"):
        r = res[key]
        print(f"  {key:<10} write {r['write_msgs_per_s']:9.0f} msg/s ({r['write_us_per_msg']:.1f} µs), "
              f"{r['bytes'] / 1e6:6.2f} MB, read {r['read_msgs_per_s']:9.0f} msg/s, "
              f"salvage {r['salvage_msgs_per_s']:9.0f} msg/s")
