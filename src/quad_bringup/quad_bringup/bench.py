"""Speed benchmarks (`quadfly bench ...`). Timings live here, never in tests."""
from __future__ import annotations

import platform
import time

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


def bench_sim(sim_seconds: float = 20.0) -> dict:
    """The 1 kHz closed loop (plant + controller + frame conversions + logging) of the paper's
    regulation, and each core's step on its own."""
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
    return {"python": platform.python_version(), "machine": platform.machine(),
            "closed_loop_1khz_sim_s_per_wall_s": loop_rate, "controller_step_us": ctrl_us,
            "plant_rk4_step_us": plant_us, "sim_seconds": float(tr.t_s[-1])}


def print_sim(res: dict) -> None:
    print(f"quadfly bench sim  (Python {res['python']}, {res['machine']})")
    print(f"  closed loop at 1 kHz, {res['sim_seconds']:.0f} s simulated: "
          f"{res['closed_loop_1khz_sim_s_per_wall_s']:.1f} simulated s per wall s")
    print(f"  controller step (eqs. 7-20, 38, 44): {res['controller_step_us']:.2f} µs")
    print(f"  plant RK4 step (1 ms):               {res['plant_rk4_step_us']:.2f} µs")
