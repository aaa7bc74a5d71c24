"""The paper's controller: quaternion SOSM attitude law (eqs. 7-20) + position torque (38) + thrust (44).

Frames are the paper's (see ``frames``): world I (z down), body A (FRD). Time in seconds.
Model-free: the only model terms are m and g of eq. 44. One ``step`` per measurement sample,
deterministic, taking the measured interval since the previous sample.

Two readings of the paper made explicit here (docs/paper-notes.md has the measurements):

* eq. 16 is printed as q_e = -q0 q_d + q0d q - [q×] q_d, which with the Hamilton product is
  vec(q ⊗ q_d*), an error expressed in frame I. Eqs. 7 and 31 pair q_e with the body-frame rate
  error Ω - Ω_d, whose kinematics belong to vec(q_d* ⊗ q) = -q0 q_d + q0d q + [q×] q_d.
  We use the body-frame error; the two differ only in the sign of the cross term, which vanishes
  when q_d = 1 (regulation) or when q and q_d turn about one axis (the loop).
* eq. 15 needs t0: it is the activation instant, and again every time the reference changes
  segment (the loop switches Ω_d abruptly), so that S_q(t0) = 0 as the proof requires.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .gains import SosmGains
from .quaternion import Quat, Vec3


@dataclass(frozen=True, slots=True)
class Measurement:
    """Vehicle state as the controller sees it, in the paper's frames."""

    pos_i: Vec3      # ξ, position of the centre of mass in I [m]
    vel_i: Vec3      # ξ̇ in I [m/s]
    q_ia: Quat       # attitude, rotation A -> I (Hamilton, scalar first)
    omega_a: Vec3    # Ω, body angular velocity in A [rad/s]


@dataclass(frozen=True, slots=True)
class Reference:
    """What the controller is asked to do, in the paper's frames."""

    pos_i: Vec3            # (x_d, y_d, z_d) in I [m]
    q_id: Quat             # q_d, desired attitude A_d -> I
    omega_d_a: Vec3        # Ω_d, desired body rate [rad/s] (eq. 7)
    position_control: bool  # eqs. 38 and 44 active; off: τ_p = 0 and T = m g (Sec. III-C loop)
    segment: int           # reference segment id; a change restarts t0 of eq. 15


@dataclass(frozen=True, slots=True)
class Output:
    """Command and internal signals of one step (torques in A [N·m], thrust [N])."""

    torque_a: Vec3   # τ = τ_a + τ_p, body A (FRD)
    thrust_n: float  # T of eq. 44, along -e_z^b
    tau_a: Vec3      # eq. 20
    tau_p: Vec3      # eq. 38
    q0e: float       # scalar part of the attitude error
    q_e: Vec3        # vector part of the attitude error (eq. 16)
    s_q: Vec3        # sliding surface (eq. 13) [rad/s]
    sigma: Vec3      # integral of sgn(S_q) (eq. 12) [s]
    s_d: Vec3        # eq. 15 [rad/s]
    s_r: Vec3        # eq. 17 [rad/s]


def _sgn(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


class SosmController:
    """Stateful controller: σ (eq. 12), S(t0) and the time since t0 (eq. 15)."""

    __slots__ = ("gains", "_sigma", "_s_t0", "_since_t0", "_segment", "_active")

    def __init__(self, gains: SosmGains):
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        """Deactivate: the next step is t0 (activation) with σ = 0."""
        self._sigma = [0.0, 0.0, 0.0]
        self._s_t0 = (0.0, 0.0, 0.0)
        self._since_t0 = 0.0
        self._segment = None
        self._active = False

    def set_gains(self, gains: SosmGains) -> None:
        """Swap the gain set between two steps (the state is kept)."""
        self.gains = gains

    @property
    def sigma(self) -> Vec3:
        return (self._sigma[0], self._sigma[1], self._sigma[2])

    def step(self, meas: Measurement, ref: Reference, dt_s: float) -> Output:
        """One control step; ``dt_s`` is the measured interval since the previous sample [s]."""
        g = self.gains
        alpha = g.alpha

        # Attitude error q_e = q_d* ⊗ q (eq. 16, body-frame reading, see module docstring).
        q0, q1, q2, q3 = meas.q_ia
        d0, d1, d2, d3 = ref.q_id
        q0e = d0 * q0 + d1 * q1 + d2 * q2 + d3 * q3
        e1 = -q0 * d1 + d0 * q1 + (q2 * d3 - q3 * d2)
        e2 = -q0 * d2 + d0 * q2 + (q3 * d1 - q1 * d3)
        e3 = -q0 * d3 + d0 * q3 + (q1 * d2 - q2 * d1)

        w1, w2, w3 = meas.omega_a
        wd1, wd2, wd3 = ref.omega_d_a
        # Ω_e (7) and S (14)
        s1 = (w1 - wd1) + alpha * e1
        s2 = (w2 - wd2) + alpha * e2
        s3 = (w3 - wd3) + alpha * e3

        # t0 of eq. 15: activation, and every change of reference segment.
        if not self._active or ref.segment != self._segment:
            self._active = True
            self._segment = ref.segment
            self._s_t0 = (s1, s2, s3)
            self._since_t0 = 0.0
        else:
            self._since_t0 += dt_s
        decay = math.exp(-g.k_sd * self._since_t0)
        sd1, sd2, sd3 = self._s_t0[0] * decay, self._s_t0[1] * decay, self._s_t0[2] * decay  # (15)
        sq1, sq2, sq3 = s1 - sd1, s2 - sd2, s3 - sd3  # (13)

        # σ̇ = sgn(S_q) (12) over the measured interval, with the current sign; bounded by sigma_max.
        smax = g.sigma_max
        sig = self._sigma
        sig[0] = min(smax, max(-smax, sig[0] + _sgn(sq1) * dt_s))
        sig[1] = min(smax, max(-smax, sig[1] + _sgn(sq2) * dt_s))
        sig[2] = min(smax, max(-smax, sig[2] + _sgn(sq3) * dt_s))

        gm1, gm2, gm3 = g.gamma_diag
        # S_r = Ω - Ω_r (10) with Ω_r of eq. 11, which is S_q + γσ (17).
        sr1 = sq1 + gm1 * sig[0]
        sr2 = sq2 + gm2 * sig[1]
        sr3 = sq3 + gm3 * sig[2]
        kd1, kd2, kd3 = g.kd_diag
        ta1, ta2, ta3 = -kd1 * sr1, -kd2 * sr2, -kd3 * sr3  # (20)

        x, y, z = meas.pos_i
        vx, vy, vz = meas.vel_i
        xd, yd, zd = ref.pos_i
        if ref.position_control:
            tp1 = -g.k1 * vy - g.k2 * (y - yd)              # (38) roll from y
            tp2 = g.k1_bar * vx + g.k2_bar * (x - xd)       # (38) pitch from x
            thrust = g.mass_kg * (g.l1 * vz + g.l2 * (z - zd) + g.gravity_mps2)  # (44)
        else:
            tp1 = tp2 = 0.0
            thrust = g.mass_kg * g.gravity_mps2
        tp3 = 0.0

        return Output(
            torque_a=(ta1 + tp1, ta2 + tp2, ta3 + tp3), thrust_n=thrust,
            tau_a=(ta1, ta2, ta3), tau_p=(tp1, tp2, tp3),
            q0e=q0e, q_e=(e1, e2, e3), s_q=(sq1, sq2, sq3),
            sigma=(sig[0], sig[1], sig[2]), s_d=(sd1, sd2, sd3), s_r=(sr1, sr2, sr3))
