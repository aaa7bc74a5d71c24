"""Closed loop of the cores, wired directly (no DDS): plant at its own step, controller at its rate.

This is where ROS frames meet the paper's: the plant speaks ENU/FLU, the controller I/A (see
``quad_sosm_control.frames``), and the conversions happen here, once per controller step, exactly
as the controller node will do at its topics.
"""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from quad_sim_node.rigid_body import PlantState, RigidBodyPlant
from quad_sim_node.vehicle import VehicleParams
from quad_sosm_control import frames
from quad_sosm_control.gains import SosmGains
from quad_sosm_control.sosm import Measurement, Reference, SosmController


@dataclass
class Trace:
    """One row per controller step. World ENU / body FLU for the vehicle (ROS frames, for plots);
    the controller's own signals in its frames (I, A) as it computed them."""

    t_s: np.ndarray            # (N,)
    pos_enu_m: np.ndarray      # (N, 3)
    vel_enu_mps: np.ndarray    # (N, 3)
    q_enu_flu: np.ndarray      # (N, 4) w, x, y, z
    q_ia: np.ndarray           # (N, 4) the attitude as the controller sees it (paper frames)
    omega_flu_rps: np.ndarray  # (N, 3)
    ref_pos_enu_m: np.ndarray  # (N, 3)
    q_id: np.ndarray           # (N, 4) desired attitude, paper frames
    segment: np.ndarray        # (N,) reference segment id
    torque_a_nm: np.ndarray    # (N, 3) τ = τ_a + τ_p, body A (FRD)
    tau_a_nm: np.ndarray       # (N, 3)
    tau_p_nm: np.ndarray       # (N, 3)
    thrust_n: np.ndarray       # (N,) commanded (before the plant's T >= 0 clamp)
    q0e: np.ndarray            # (N,)
    q_e: np.ndarray            # (N, 3)
    s_q: np.ndarray            # (N, 3)
    sigma_s: np.ndarray        # (N, 3)
    wall_s: float = 0.0        # wall-clock time the run took

    @property
    def tilt_deg(self) -> np.ndarray:
        q = self.q_enu_flu
        r22 = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
        return np.degrees(np.arccos(np.clip(r22, -1.0, 1.0)))

    @property
    def attitude_error_deg(self) -> np.ndarray:
        return np.degrees(2.0 * np.arctan2(np.linalg.norm(self.q_e, axis=1), np.abs(self.q0e)))


def measurement_from_plant(s: PlantState) -> Measurement:
    """The boundary conversion ROS frames -> paper frames (what the controller node does)."""
    return Measurement(pos_i=frames.vec_i_from_enu(s.pos_w), vel_i=frames.vec_i_from_enu(s.vel_w),
                       q_ia=frames.q_ia_from_q_enu_flu(s.q_wb), omega_a=frames.vec_a_from_flu(s.omega_b))


def run_closed_loop(vehicle: VehicleParams, gains: SosmGains, reference: Callable[[float], Reference],
                    duration_s: float, plant_dt_s: float, control_rate_hz: float,
                    initial: PlantState | None = None, label: str = "",
                    progress: bool = False, stop_if_diverged: bool = True) -> Trace:
    """Fly ``reference`` for ``duration_s``; the controller runs every 1/control_rate_hz (ZOH)."""
    ratio = 1.0 / (control_rate_hz * plant_dt_s)
    n_sub = int(round(ratio))
    if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * ratio:
        raise ValueError(f"control_rate_hz = {control_rate_hz}: its period must be a whole number of "
                         f"plant steps ({plant_dt_s} s)")
    dt_c = n_sub * plant_dt_s
    plant = RigidBodyPlant(vehicle, plant_dt_s, initial)
    ctrl = SosmController(gains)
    n = int(math.floor(duration_s / dt_c + 1e-9)) + 1
    rows = []
    t0 = time.perf_counter()
    next_report = 0.1
    dt_meas = 0.0
    for k in range(n):
        t = k * dt_c
        s = plant.state
        meas = measurement_from_plant(s)
        ref = reference(t)
        out = ctrl.step(meas, ref, dt_meas)
        dt_meas = dt_c
        rows.append((t, s, meas.q_ia, ref, out))
        if stop_if_diverged and not (abs(s.pos_w[0]) + abs(s.pos_w[1]) + abs(s.pos_w[2]) < 1e4
                                     and math.isfinite(out.thrust_n)):
            break
        torque_flu = frames.vec_flu_from_a(out.torque_a)
        for _ in range(n_sub):
            plant.step(out.thrust_n, torque_flu)
        if progress and k / n >= next_report:
            print(f"[{label}] {100 * k / n:3.0f}%  t = {t:6.2f} / {duration_s:.2f} s", file=sys.stderr)
            next_report += 0.1
    wall = time.perf_counter() - t0
    return _trace(rows, wall)


def _trace(rows, wall_s: float) -> Trace:
    def arr(f):
        return np.array([f(r) for r in rows], dtype=float)
    return Trace(
        t_s=arr(lambda r: r[0]),
        pos_enu_m=arr(lambda r: r[1].pos_w), vel_enu_mps=arr(lambda r: r[1].vel_w),
        q_enu_flu=arr(lambda r: r[1].q_wb), q_ia=arr(lambda r: r[2]),
        omega_flu_rps=arr(lambda r: r[1].omega_b),
        ref_pos_enu_m=arr(lambda r: frames.vec_enu_from_i(r[3].pos_i)),
        q_id=arr(lambda r: r[3].q_id), segment=arr(lambda r: r[3].segment),
        torque_a_nm=arr(lambda r: r[4].torque_a), tau_a_nm=arr(lambda r: r[4].tau_a),
        tau_p_nm=arr(lambda r: r[4].tau_p), thrust_n=arr(lambda r: r[4].thrust_n),
        q0e=arr(lambda r: r[4].q0e), q_e=arr(lambda r: r[4].q_e), s_q=arr(lambda r: r[4].s_q),
        sigma_s=arr(lambda r: r[4].sigma), wall_s=wall_s)
