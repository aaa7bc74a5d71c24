"""The second implementation the batched engine is pinned to: a ``FlightSpec`` flown on the scalar
cores (``Simulator`` = rigid_body + motors + mocap + disturbances, the bridge's ``Mixer``, the
control_api controllers), in the loop of ``quadfly bench control`` (control_bench.run) with the two
errors a spec adds (the mixer's believed geometry, the per-motor thrust gain). Rows carry the kernel's
trace columns (quad_batch.kernel X_*)."""
from __future__ import annotations

import math

import numpy as np

from quad_bridge.mixer import Mixer
from quad_sim_node.rigid_body import PlantState
from quad_sim_node.simulator import Simulator
from quad_sosm_control import frames
from quad_sosm_control import quaternion as qt
from quad_sosm_control.control_api import AttitudeTarget, State, Target
from quad_sosm_control.flatness import FlatPoint
from quad_sosm_control.references import PaperLoopReference
from quad_batch.spec import FlightSpec, PaperLoop, start_point


def target_function(source):
    """t -> control_api.Target, as control_bench.scenarios builds them."""
    if not isinstance(source, PaperLoop):
        return lambda t: Target(source.at(t))
    s0 = source.start_enu_m
    ref = PaperLoopReference(source.params, frames.vec_i_from_enu((s0[0], s0[1], 0.0)))

    def loop_target(t):
        rr = ref.at(t)
        pos = frames.vec_enu_from_i(rr.pos_i)
        if rr.position_control:
            return Target(FlatPoint(pos), segment=rr.segment)
        return Target(FlatPoint(pos), AttitudeTarget(frames.q_enu_flu_from_q_ia(rr.q_id),
                                                     frames.vec_flu_from_a(rr.omega_d_a), source.hover_thrust_n),
                      rr.segment)
    return loop_target


def fly_scalar(spec: FlightSpec) -> tuple[dict, np.ndarray]:
    """(figures as quad_batch.engine.result names them, trace rows)."""
    sc, w = spec.scenario, spec.world
    target = target_function(sc.source)
    is_loop = isinstance(sc.source, PaperLoop)
    start = start_point(sc.source)
    sim = Simulator(w, PlantState.at_rest(start))
    hover = w.vehicle.mass_kg * w.vehicle.gravity_mps2
    sim.motors.thrust_n = [hover / 4] * 4
    mixer = Mixer(spec.mixer)
    gain = spec.thrust_gain

    def command(thrust, torque):
        sim.set_motor_commands([g * f for g, f in zip(gain, mixer.mix(thrust, torque).thrust_n)])
    command(hover, (0.0, 0.0, 0.0))
    ctrl = spec.controller
    ctrl.reset()
    t0 = sc.settle_s
    t_end = t0 + sc.duration_s
    last_stamp = None
    rows, errs = [], []
    crashed, why, crash_t = False, "", None
    world_omega = w.mocap.twist_angular_frame == "world"
    while sim.t_s < t_end and not crashed:
        samples = sim.advance_to_next_event(t_end)
        if not samples:
            break
        for smp in samples:
            t = smp.stamp_s - t0
            tgt = target(t) if t >= 0 else (target(0.0) if is_loop else Target(FlatPoint(tuple(start))))
            dt = 0.0 if last_stamp is None else smp.stamp_s - last_stamp
            last_stamp = smp.stamp_s
            omega = qt.rotate(qt.conj(smp.q_wb), smp.omega) if world_omega else smp.omega    # control_bench.run
            cmd = ctrl.step(State(smp.pos_w, smp.vel_w, smp.q_wb, omega), tgt, dt)
            if not (math.isfinite(cmd.thrust_n) and all(math.isfinite(x) for x in cmd.torque_flu)):
                crashed, why, crash_t = True, "non-finite command", sim.t_s - t0
                break
            command(cmd.thrust_n, cmd.torque_flu)
            st = sim.state
            tt = sim.t_s - t0
            ref_now = target(tt) if tt >= 0 else tgt
            err = math.dist(st.pos_w, ref_now.point.pos_enu)
            if tt >= sc.score_from_s:
                errs.append(err)
            rows.append((tt, *st.pos_w, *st.vel_w, *st.q_wb, *st.omega_b, *ref_now.point.pos_enu, cmd.thrust_n,
                         *cmd.torque_flu, smp.stamp_s, *smp.pos_w, *sim.motors.thrust_n))
            if st.pos_w[2] <= 0.01:
                crashed, why, crash_t = True, "ground contact", tt
            elif err > sc.crash_error_m:
                crashed, why, crash_t = True, "position error", tt
            if crashed:
                break
    e = np.array(errs)
    figures = {"rms_m": float(np.sqrt(np.mean(e ** 2))) if len(e) else None,
               "max_m": float(e.max()) if len(e) else None, "crashed": crashed, "crash_reason": why,
               "crash_time_s": crash_t, "controller_steps": len(rows), "mocap_dropped": sim.mocap.dropped}
    return figures, np.array(rows)
