"""Tracking mode: the paper's quaternion SOSM attitude loop (eqs. 7–20, unchanged, model-free)
driven by a desired attitude and body rate from the reference trajectory (differential flatness),
instead of the paper's position torque (eq. 38) and altitude thrust (eq. 44).

What replaces what (docs/tracking-mode.md has the reasons and the measurements):

* eq. 38 (τ_p from velocity and position, q_d = 1)  ->  a commanded specific force
      a_c = a_ref + K_p e_p + K_v e_v + K_i ∫e_p + g e_z        (ENU; e = reference − measured)
  with |∫e_p| bounded and the tilt of a_c limited; q_d from a_c and the reference yaw, Ω_d from the
  reference jerk (``flatness``). τ_p = 0: position acts through the attitude only.
* eq. 44 (T = m(l1 ż + l2 (z − z_d) + g))  ->  T = m a_c·z_b (tilt compensation: the measured body z),
  limited to [thrust_min, thrust_max]; the horizontal part of a_c scaled by κ = (g + K_i∫e_z)/g, the
  thrust shortfall the z integral has found (a mass or thrust-calibration error; model-free).
* eq. 16 with "q0e > 0 without loss of generality"  ->  the short way: q_d is replaced by −q_d (the
  same attitude) whenever q0e < −h, and back when q0e > h: no unwinding, and noise around q0e = 0
  cannot make the error chatter between the two ways.
* eq. 12's σ: bounded by sigma_max (as in paper mode), and reset with S_d (eq. 15's t0) at
  activation, after a motion-capture gap, and when the short-way sign flips (the error it integrated
  belongs to the other way round).
* eq. 20's τ = −K_d S_r, plus (``angular_feedforward``) τ_ff = J Ω̇_d + Ω_d × J Ω_d: Ω̇_d from the
  reference's snap (``flatness.body_acceleration_feedforward``), J the model's (``predictor``): the
  SOSM then tracks an accelerating Ω_d without holding an error to make the torque. The gyroscopic
  term uses Ω_d, not the measured Ω (noise-free, like the rest of the feed-forward; with the measured
  rate the nutation of the paper's 5 Hz loop fed back through it and the loop crashed in 3 of 3 seeds).

Delay compensation (``predictor``: the state when the command takes effect, and a lead for the
motors) wraps this law from outside (``predictor.Compensated``), as it wraps the baselines.
"""
from __future__ import annotations

from dataclasses import dataclass

from quad_common.config import Validated, param

from . import flatness, frames
from . import quaternion as qt
from .control_api import State, Target, Wrench
from .gains import SosmGains
from .predictor import PredictorParams
from .quaternion import Quat, Vec3
from .sosm import Measurement, Reference, SosmController


@dataclass(frozen=True)
class TrackingParams(Validated):
    """The tracking mode's position loop (the attitude loop keeps the SOSM gains)."""

    kp_diag: Vec3 = param("K_p: commanded acceleration per position error (x, y, z)", "1/s²", lo=0.0, lo_open=True, hi=1000000.0)
    kv_diag: Vec3 = param("K_v: commanded acceleration per velocity error", "1/s", lo=0.0, lo_open=True, hi=1000000.0)
    ki_diag: Vec3 = param("K_i: commanded acceleration per integrated position error (0: none)", "1/s³", lo=0.0, hi=1000000.0)
    integral_max_mps2: float = param("bound on each axis of K_i ∫e_p (anti-windup)", "m/s²", lo=0.0, hi=1000.0)
    integral_zone_m: Vec3 = param("∫e_p integrates only while |e_p| of that axis is below this (a step or a "
                                  "transient does not wind it up)", "m", lo=0.0, lo_open=True, hi=1000.0)
    tilt_max_rad: float = param("largest tilt of the commanded thrust direction", "rad", lo=0.05, hi=1.4)
    thrust_min_n: float = param("collective thrust floor while tracking", "N", lo=0.0, hi=1000.0)
    thrust_max_n: float = param("collective thrust the position loop may ask for; below the motors' sum, so "
                                "that attitude keeps torque headroom", "N", lo=0.0, lo_open=True, hi=1000.0)
    short_way_hysteresis: float = param("h: the short-way sign flips when q0e crosses -h", "", lo=0.0, hi=0.5)
    attitude_construction: str = param("q_d from the commanded force and the reference yaw: 'heading' (body x "
                                       "in the vertical plane of the heading, Lee et al.) or 'tilt_yaw' (the "
                                       "shortest tilt after the yaw: no yaw torque on fast circles)",
                                       choices=tuple(flatness.CONSTRUCTIONS))
    angular_feedforward: bool = param("add τ_ff = J Ω̇_d + Ω_d × J Ω_d (Ω̇_d from the reference's snap, J of "
                                      "predictor.model_inertia_flu_kgm2) to the SOSM torque")
    predictor: PredictorParams

    def _validate(self) -> None:
        if self.thrust_min_n >= self.thrust_max_n:
            self._fail("thrust_min_n", f"must be below thrust_max_n = {self.thrust_max_n}")


def _matvec(m, v: Vec3) -> Vec3:
    return tuple(m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3))


def _clamp(x: float, m: float) -> float:
    return min(m, max(-m, x))


class TrackingSosm:
    """Tracking mode (``control_api.Controller``)."""

    name = "sosm_tracking"

    def __init__(self, gains: SosmGains, params: TrackingParams):
        self.gains, self.params = gains, params
        self.sosm = SosmController(gains)
        self.reset()

    def reset(self) -> None:
        self.sosm.reset()
        self._int = [0.0, 0.0, 0.0]
        self._sign = 1.0
        self.flips = 0
        self.last = None

    def short_way(self, q_ia: Quat, q_id: Quat) -> Quat:
        """q_d or −q_d, whichever keeps q0e = <q_d, q> on the current side of the hysteresis band."""
        # sum over a tuple (the same floats into sum() as the generator gave it; issue 14)
        dot = sum((q_id[0] * q_ia[0], q_id[1] * q_ia[1], q_id[2] * q_ia[2], q_id[3] * q_ia[3])) * self._sign
        if dot < -self.params.short_way_hysteresis:
            self._sign = -self._sign
            self.flips += 1
            self.sosm.reset()           # σ and S_d belong to the other way round
        return q_id if self._sign > 0 else (-q_id[0], -q_id[1], -q_id[2], -q_id[3])

    def commanded_acceleration(self, s: State, ref: flatness.FlatPoint, dt_s: float) -> Vec3:
        p, g = self.params, self.gains
        a = []
        for i in range(3):
            e = ref.pos_enu[i] - s.pos_enu[i]
            ev = ref.vel_enu[i] - s.vel_enu[i]
            if p.ki_diag[i] > 0.0 and abs(e) < p.integral_zone_m[i]:
                self._int[i] = _clamp(self._int[i] + p.ki_diag[i] * e * dt_s, p.integral_max_mps2)
            a.append(ref.acc_enu[i] + p.kp_diag[i] * e + p.kv_diag[i] * ev + self._int[i])
        a[2] += g.gravity_mps2
        # The z integral holds what the thrust lacks against gravity: a mass or thrust-calibration
        # error, which scales every acceleration the thrust makes. Scale the horizontal part alike
        # (κ = (g + I_z)/g), else a 30 % heavier vehicle flies a 0.3 Hz circle ~14 cm off.
        kappa = max(0.5, min(2.0, (g.gravity_mps2 + self._int[2]) / g.gravity_mps2))
        a[0] *= kappa
        a[1] *= kappa
        return flatness.limit_specific_force((a[0], a[1], a[2]), g.gravity_mps2, p.tilt_max_rad,
                                             p.thrust_max_n / g.mass_kg)

    def step(self, s: State, target: Target, dt_s: float) -> Wrench:
        g, p = self.gains, self.params
        q_ia = frames.q_ia_from_q_enu_flu(s.q_enu_flu)
        meas = Measurement(frames.vec_i_from_enu(s.pos_enu), frames.vec_i_from_enu(s.vel_enu), q_ia,
                           frames.vec_a_from_flu(s.omega_flu))
        wdot_flu = (0.0, 0.0, 0.0)
        if target.attitude is not None:          # attitude-only flight (the paper's loop): as given
            q_d_enu, w_d_flu, thrust = target.attitude.q_enu_flu, target.attitude.omega_flu, target.attitude.thrust_n
        else:
            pt = target.point
            a_c = self.commanded_acceleration(s, pt, dt_s)
            q_d_enu, w_d_flu, _, _ = flatness.desired(pt, a_c, p.attitude_construction)
            if p.angular_feedforward:
                wdot_flu = flatness.body_acceleration_feedforward(a_c, pt.jerk_enu, pt.snap_enu, pt.yaw_rad,
                                                                  pt.yaw_rate_rps, construction=p.attitude_construction)
            zb = qt.rotate(s.q_enu_flu, (0.0, 0.0, 1.0))
            thrust = g.mass_kg * sum((a_c[0] * zb[0], a_c[1] * zb[1], a_c[2] * zb[2]))
            thrust = min(p.thrust_max_n, max(p.thrust_min_n, thrust))
        q_id = self.short_way(q_ia, frames.q_ia_from_q_enu_flu(q_d_enu))
        ref = Reference(meas.pos_i, q_id, frames.vec_a_from_flu(w_d_flu), False, target.segment)
        out = self.sosm.step(meas, ref, dt_s)
        self.last = out
        torque = frames.vec_flu_from_a(out.tau_a)
        if p.angular_feedforward:
            w = w_d_flu              # the reference's: noise-free, like Ω_d and Ω̇_d
            j = p.predictor.inertia
            jw = _matvec(j, w)
            jwd = _matvec(j, wdot_flu)
            torque = (torque[0] + jwd[0] + w[1] * jw[2] - w[2] * jw[1], torque[1] + jwd[1] + w[2] * jw[0] - w[0] * jw[2],
                      torque[2] + jwd[2] + w[0] * jw[1] - w[1] * jw[0])
        return Wrench(thrust, torque, q_d_enu,
                      {"q0e": out.q0e, "s_q": out.s_q, "sigma": out.sigma, "flips": self.flips})
