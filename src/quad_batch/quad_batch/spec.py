"""What one flight of the batch is, and how it is packed into the kernel's arrays.

A ``FlightSpec`` says the same things the scalar harness (``quad_bringup.control_bench.run``) is
given, plus the two errors a real vehicle has that a params file of the simulator cannot say:

* ``mixer``: the geometry the vehicle's mixer believes (the bridge's calibration). The true motor
  positions are the world's ``motors.positions_flu_m``: a centre-of-mass offset moves the true ones
  and leaves the mixer's where they were;
* ``thrust_gain``: per motor, the thrust the motor really makes per newton commanded (1 + the
  thrust-map error).

Packing is strict: every field of a controller's parameter set must be one the kernel implements,
so that a parameter added to a scalar core later (a predictor, a feed-forward) stops the batched
engine with its name instead of being ignored. Porting it is a kernel change plus a conformance case.
"""
from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass

import numpy as np

from quad_bridge.mixer import Mixer, MixerParams
from quad_common.config import ConfigError
from quad_sim_node.rigid_body import PlantState
from quad_sim_node.simulator import SimParams
from quad_sosm_control import frames
from quad_sosm_control.baselines import CascadedPid, LeeSe3, PaperSosm
from quad_sosm_control.predictor import Compensated
from quad_sosm_control.references import PaperLoopParams
from quad_sosm_control.tracking import TrackingSosm
from quad_sosm_control.trajectories import Circle, FigureEight, Step

from . import kernel as K

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class PaperLoop:
    """The paper's loop (Sec. III-C) as ``quadfly bench control`` flies it: from a hover at
    ``start_enu_m``, position control off during the loops at ``hover_thrust_n``."""

    params: PaperLoopParams
    start_enu_m: Vec3
    hover_thrust_n: float


@dataclass(frozen=True)
class ScenarioSpec:
    """The reference and how a flight is scored (times from the end of the settle)."""

    name: str
    source: Step | Circle | FigureEight | PaperLoop
    settle_s: float          # hover at the start point first
    duration_s: float
    score_from_s: float      # RMS and max of the position error from here on
    crash_error_m: float     # a position error beyond this is a crash (math.inf: never, as the loop)


@dataclass(frozen=True)
class FlightSpec:
    controller: object                    # a control_api controller (its parameters are packed)
    world: SimParams                      # the true vehicle, motors, motion capture (seed), disturbances
    scenario: ScenarioSpec
    mixer: MixerParams                    # what the vehicle's mixer believes
    thrust_gain: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    link: object = None                   # the radio (quad_bringup.radio.Link); the kernel has none: None or ideal


def nominal_mixer(world: SimParams) -> MixerParams:
    """The mixer of a vehicle whose calibration is its true geometry (what the bench flies)."""
    m = world.motors
    return MixerParams("x", m.positions_flu_m, m.yaw_signs, m.yaw_moment_coeff_m, m.thrust_min_n, m.thrust_max_n)


# ---- controllers -------------------------------------------------------------------------------
_SOSM_FIELDS = ("kd_diag", "gamma_diag", "alpha", "k_sd", "sigma_max", "k1", "k2", "k1_bar", "k2_bar", "l1",
                "l2", "mass_kg", "gravity_mps2")
_TRACKING_FIELDS = ("kp_diag", "kv_diag", "ki_diag", "integral_max_mps2", "integral_zone_m", "tilt_max_rad",
                    "thrust_min_n", "thrust_max_n", "short_way_hysteresis", "attitude_construction")
_LEE_FIELDS = ("mass_kg", "gravity_mps2", "inertia_flu_kgm2", "kx", "kv", "kr_rad_s2", "kw_rad_s", "tilt_max_rad",
               "thrust_max_n", "attitude_construction")
_PID_FIELDS = ("mass_kg", "gravity_mps2", "pos_p", "vel_p", "vel_i", "vel_d", "vel_i_max_mps2", "att_p", "rate_p",
               "rate_i", "rate_d", "rate_i_max_nm", "rate_max_rps", "tilt_max_rad", "thrust_max_n", "attitude_construction")


# Fields the kernel implements at one value only (the scalar core's other branches are not ported):
# packing refuses any other value with the field's name and value.
_FIXED = {"angular_feedforward": False, "predictor.enabled": False}
_CODES = {"attitude_construction": {"heading": K.CONSTR_HEADING, "tilt_yaw": K.CONSTR_TILT_YAW}}


def _values(obj, names: tuple[str, ...]) -> list[float]:
    cls = type(obj).__name__
    have = tuple(f.name for f in dataclasses.fields(obj))
    fixed = {k: v for k, v in _FIXED.items() if k.split(".")[0] in have}
    new = [n for n in have if n not in names and n not in {k.split(".")[0] for k in fixed}]
    if new:
        raise ConfigError(f"the batched engine does not implement {cls}."
                          f"{', '.join(new)} (added after quad_batch/kernel.py was ported): port it there and "
                          "add its case to test/test_batch_conformance.py")
    for path, required in fixed.items():
        v = obj
        for part in path.split("."):
            v = getattr(v, part)
        if v != required:
            raise ConfigError(f"the batched engine implements {cls}.{path} = {required!r} only, is {v!r}: port "
                              "the other case to quad_batch/kernel.py with its case in test/test_batch_conformance.py")
    out: list[float] = []
    for n in names:
        v = getattr(obj, n)
        if n in _CODES:
            v = _CODES[n][v]
        out += [float(x) for x in v] if isinstance(v, tuple) else [float(v)]
    return out


def pack_controller(ctrl) -> tuple[int, np.ndarray]:
    """(law, C row) of a control_api controller."""
    row = np.zeros(K.C_SIZE)
    if isinstance(ctrl, TrackingSosm):
        v = _values(ctrl.gains, _SOSM_FIELDS) + _values(ctrl.params, _TRACKING_FIELDS)
        law = K.LAW_TRACKING
    elif isinstance(ctrl, PaperSosm):
        v = _values(ctrl.sosm.gains, _SOSM_FIELDS)
        law = K.LAW_PAPER
    elif isinstance(ctrl, LeeSe3):
        p = ctrl.p
        _values(p, _LEE_FIELDS)
        # the instance's K_R, K_Ω [N·m/rad, N·m·s/rad]: the gains per unit inertia times its diagonal
        v = [p.mass_kg, p.gravity_mps2, *p.inertia_flu_kgm2, *p.kx, *p.kv, *ctrl.kR, *ctrl.kW, p.tilt_max_rad,
             p.thrust_max_n, _CODES["attitude_construction"][p.attitude_construction]]
        law = K.LAW_LEE
    elif isinstance(ctrl, CascadedPid):
        v = _values(ctrl.p, _PID_FIELDS)
        law = K.LAW_PID
    elif isinstance(ctrl, Compensated):
        raise ConfigError(f"the batched engine has no kernel for the delay compensation (predictor.Compensated, "
                          f"controller {ctrl.name!r}, predictor.enabled = {ctrl.predictor.params.enabled!r}): "
                          "fly the law without it")
    else:
        raise ConfigError(f"the batched engine has no kernel for {type(ctrl).__name__}")
    row[:len(v)] = v
    return law, row


# ---- the world ------------------------------------------------------------------------------
def queue_capacity(latency_s: float, jitter_s: float, rate_hz: float, poll_hz: float) -> int:
    """Samples in flight at most: the latency plus the largest jitter (3σ) plus the wait for the
    driver's next poll (one poll period) over a sample period, and spare."""
    wait_s = 1.0 / poll_hz if poll_hz > 0.0 else 0.0
    return int(math.ceil((latency_s + 3.0 * jitter_s + wait_s) * rate_hz)) + 3


def pack_world(spec: FlightSpec) -> np.ndarray:
    w, sc = spec.world, spec.scenario
    if w.motors.model != "motors":
        raise ConfigError("the batched engine drives per-motor commands (as quadfly bench control): "
                          f"motors.model must be 'motors', is {w.motors.model!r}")
    if not w.mocap.stream_velocity:
        raise ConfigError("the batched engine hands the controller the sample's velocity and angular velocity (as "
                          "quadfly bench control): mocap.stream_velocity false (no twist) is not modelled, is False")
    k = spec.link
    if k is not None and (k.latency_s, k.jitter_s, k.loss) != (0.0, 0.0, 0.0):
        raise ConfigError("the batched engine has no radio between the controller and the vehicle (quadfly bench "
                          f"control's ideal_10ms world): link must be None or an ideal Link(), is {k!r}")
    v, m, mc, d = w.vehicle, w.motors, w.mocap, w.disturbances
    row = np.zeros(K.W_SIZE)
    j = v.inertia
    row[K.W_MASS], row[K.W_G] = v.mass_kg, v.gravity_mps2
    row[K.W_J:K.W_J + 9] = j.ravel()
    row[K.W_JINV:K.W_JINV + 9] = np.linalg.inv(j).ravel()        # as RigidBodyPlant
    row[K.W_DT] = w.plant_dt_s
    row[K.W_ALLOC:K.W_ALLOC + 16] = m.allocation().ravel()         # rows of A, as MotorSet
    row[K.W_MOTOR_MAX] = m.thrust_max_n
    tau = m.time_constant_s
    row[K.W_MOTOR_INSTANT] = 1.0 if tau == 0.0 else 0.0
    row[K.W_MOTOR_K] = 0.0 if tau == 0.0 else 1.0 - math.exp(-w.plant_dt_s / tau)   # MotorSet.step
    row[K.W_THRUST_GAIN:K.W_THRUST_GAIN + 4] = spec.thrust_gain
    mixer = Mixer(spec.mixer)
    row[K.W_MIX_COLS:K.W_MIX_COLS + 16] = np.asarray(mixer.a_inv).T.ravel()   # columns of A⁻¹
    row[K.W_MIX_LO], row[K.W_MIX_HI] = spec.mixer.thrust_min_n, spec.mixer.thrust_max_n
    row[K.W_MOCAP_PERIOD] = 1.0 / mc.rate_hz                        # MocapSensor.period_s
    row[K.W_LATENCY], row[K.W_JITTER] = mc.latency_s, mc.jitter_s
    row[K.W_NOISE:K.W_NOISE + 4] = (mc.position_noise_m, mc.attitude_noise_rad, mc.velocity_noise_mps,
                                    mc.angular_velocity_noise_rps)
    row[K.W_DROPOUT] = mc.dropout_probability
    row[K.W_OUTAGE_START], row[K.W_OUTAGE_LEN] = mc.outage_start_s, mc.outage_duration_s
    row[K.W_TWIST_WORLD] = 1.0 if mc.twist_angular_frame == "world" else 0.0
    row[K.W_POLL_HZ] = mc.driver_poll_hz
    row[K.W_FORCE:K.W_FORCE + 3] = d.force_w_n
    row[K.W_TORQUE:K.W_TORQUE + 3] = d.torque_b_nm
    row[K.W_GUST:K.W_GUST + 3] = d.gust_force_w_n
    row[K.W_GUST_START], row[K.W_GUST_LEN] = d.gust_start_s, d.gust_duration_s
    row[K.W_CMD_TIMEOUT] = w.command_timeout_s
    row[K.W_T0] = sc.settle_s
    row[K.W_T_END] = sc.settle_s + sc.duration_s
    row[K.W_HOVER] = v.mass_kg * v.gravity_mps2
    row[K.W_QUEUE] = queue_capacity(mc.latency_s, mc.jitter_s, mc.rate_hz, mc.driver_poll_hz)
    return row


# ---- the reference --------------------------------------------------------------------------
def start_point(source) -> Vec3:
    """Where the vehicle hovers before the scenario (control_bench.run: the target at t = -1)."""
    if isinstance(source, PaperLoop):
        return tuple(source.start_enu_m)
    return tuple(source.at(-1.0).pos_enu)


def pack_reference(sc: ScenarioSpec) -> np.ndarray:
    row = np.zeros(K.R_SIZE)
    src, p = sc.source, K.R_P
    row[K.R_START:K.R_START + 3] = start_point(src)
    row[K.R_SCORE_FROM] = sc.score_from_s
    row[K.R_CRASH_ERROR] = sc.crash_error_m
    if isinstance(src, Step):
        row[K.R_KIND] = K.REF_STEP
        row[p:p + 6] = (*src.start, *src.step)
    elif isinstance(src, Circle):
        row[K.R_KIND] = K.REF_CIRCLE
        row[p:p + 7] = (*src.c, src.r, src.phase.omega_rps, src.phase.ramp_s, src.climb_per_rad)
    elif isinstance(src, FigureEight):
        row[K.R_KIND] = K.REF_EIGHT
        row[p:p + 6] = (*src.c, src.r, src.phase.omega_rps, src.phase.ramp_s)
    elif isinstance(src, PaperLoop):
        lp = src.params
        x_i, y_i, _ = frames.vec_i_from_enu((src.start_enu_m[0], src.start_enu_m[1], 0.0))
        row[K.R_KIND] = K.REF_LOOP
        row[p:p + 9] = (x_i, y_i, lp.rise_height_m, lp.loop_start_s, lp.loop_start_s + lp.loop_count / lp.loop_rate_hz,
                        2.0 * math.pi * lp.loop_rate_hz, 1.0 if lp.loop_axis == "x" else 0.0, lp.recover_height_m,
                        src.hover_thrust_n)
    else:
        raise ConfigError(f"the batched engine has no reference kind for {type(src).__name__}")
    return row


def initial_state(sc: ScenarioSpec) -> np.ndarray:
    s = PlantState.at_rest(start_point(sc.source))
    return np.array([*s.pos_w, *s.vel_w, *s.q_wb, *s.omega_b], dtype=float)


def mt_state(seed: int) -> np.ndarray:
    """The 624 words and the index of ``random.Random(seed)``: the simulator's mocap noise stream."""
    return np.array(random.Random(int(seed)).getstate()[1], dtype=np.int64)
