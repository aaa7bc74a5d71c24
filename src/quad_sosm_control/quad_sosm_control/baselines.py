"""Controllers users would fly instead of the SOSM, on the same interface (``control_api``), for
``quadfly bench control``. World ENU, body FLU, SI.

* ``LeeSe3``: the geometric tracking controller on SE(3) of Lee, Leok & McClamroch (CDC 2010), in
  the z-up form RotorPy, RotorS and Crazyswarm2 fly; it is given the vehicle's mass and full inertia
  tensor (its model terms Ω × JΩ and the Ω_d transport term use them; Ω̇_d is taken as 0, as RotorPy,
  unless ``angular_feedforward``: then from the reference's snap).
* ``CascadedPid``: PX4-style cascade: position P -> velocity PID (with feed-forward) -> thrust
  vector -> attitude P (quaternion error) -> body-rate PID, torque out; model-free except the mass
  in the thrust (as PX4's hover thrust).
* ``PaperSosm``: the paper's law (eqs. 7–20, 38, 44) on this interface, for the same harness.
"""
from __future__ import annotations

from dataclasses import dataclass

from quad_common.config import Validated, param

from . import flatness, frames
from . import quaternion as qt
from .control_api import State, Target, Wrench
from .gains import SosmGains
from .quaternion import Vec3
from .sosm import Measurement, Reference, SosmController

Mat3 = tuple[Vec3, Vec3, Vec3]


def _matvec(m: Mat3, v: Vec3) -> Vec3:
    return tuple(m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3))


def _transpose(m: Mat3) -> Mat3:
    return tuple(tuple(m[j][i] for j in range(3)) for i in range(3))


def _matmul(a: Mat3, b: Mat3) -> Mat3:
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@dataclass(frozen=True)
class LeeParams(Validated):
    mass_kg: float = param("vehicle mass the controller is given", "kg", lo=0.0, lo_open=True, hi=100.0)
    gravity_mps2: float = param("g", "m/s²", lo=0.0, lo_open=True, hi=1000.0)
    inertia_flu_kgm2: tuple[float, ...] = param("full inertia tensor (row major) the controller is given", "kg·m²", lo=-100.0, hi=100.0)
    kx: Vec3 = param("k_x: acceleration per position error", "1/s²", lo=0.0, lo_open=True, hi=1000000.0)
    kv: Vec3 = param("k_v: acceleration per velocity error", "1/s", lo=0.0, lo_open=True, hi=1000000.0)
    kr_rad_s2: Vec3 = param("k_R / J: angular acceleration per attitude error", "1/s²", lo=0.0, lo_open=True, hi=1000000.0)
    kw_rad_s: Vec3 = param("k_Ω / J: angular acceleration per rate error", "1/s", lo=0.0, lo_open=True, hi=1000000.0)
    tilt_max_rad: float = param("largest commanded tilt", "rad", lo=0.05, hi=1.4)
    thrust_max_n: float = param("collective thrust ceiling", "N", lo=0.0, lo_open=True, hi=1000.0)
    attitude_construction: str = param("R_d from the force and the heading: 'heading' (b1_d projected, Lee et al.) "
                                       "or 'tilt_yaw' (flatness.attitude_tilt_yaw)", choices=tuple(flatness.CONSTRUCTIONS))
    angular_feedforward: bool = param("Ω̇_d from the reference's snap in M (false: Ω̇_d = 0, as RotorPy)")

    def _validate(self) -> None:
        if len(self.inertia_flu_kgm2) != 9:
            self._fail("inertia_flu_kgm2", "must have 9 elements")


class LeeSe3:
    name = "lee_se3"

    def __init__(self, p: LeeParams):
        self.p = p
        J = p.inertia_flu_kgm2
        self.J: Mat3 = ((J[0], J[1], J[2]), (J[3], J[4], J[5]), (J[6], J[7], J[8]))
        d = (J[0], J[4], J[8])
        self.kR = tuple(k * j for k, j in zip(p.kr_rad_s2, d))      # N·m/rad
        self.kW = tuple(k * j for k, j in zip(p.kw_rad_s, d))       # N·m·s/rad

    def reset(self) -> None:
        pass

    def step(self, s: State, target: Target, dt_s: float) -> Wrench:
        p = self.p
        R = qt.to_rotmat(s.q_enu_flu)
        wd_dot = (0.0, 0.0, 0.0)
        if target.attitude is not None:
            q_d, w_d, thrust = target.attitude.q_enu_flu, target.attitude.omega_flu, target.attitude.thrust_n
        else:
            ref = target.point
            a = [ref.acc_enu[i] + p.kx[i] * (ref.pos_enu[i] - s.pos_enu[i]) + p.kv[i] * (ref.vel_enu[i] - s.vel_enu[i])
                 for i in range(3)]
            f = flatness.limit_specific_force((a[0], a[1], a[2] + p.gravity_mps2), p.gravity_mps2, p.tilt_max_rad)
            q_d, w_d, _, _ = flatness.desired(target.point, f, p.attitude_construction)
            if p.angular_feedforward:
                wd_dot = flatness.body_acceleration_feedforward(f, ref.jerk_enu, ref.snap_enu, ref.yaw_rad,
                                                                ref.yaw_rate_rps, construction=p.attitude_construction)
            b3 = (R[0][2], R[1][2], R[2][2])
            thrust = min(p.thrust_max_n, max(0.0, p.mass_kg * sum(a * b for a, b in zip(f, b3))))
        Rd = qt.to_rotmat(q_d)
        E = _matmul(_transpose(Rd), R)
        Et = _transpose(E)
        # e_R = ½ (R_dᵀR − RᵀR_d)^∨,  e_Ω = Ω − RᵀR_d Ω_d
        eR = (0.5 * (E[2][1] - Et[2][1]), 0.5 * (E[0][2] - Et[0][2]), 0.5 * (E[1][0] - Et[1][0]))
        w = s.omega_flu
        wd_b = _matvec(Et, w_d)
        eW = tuple(a - b for a, b in zip(w, wd_b))
        Jw = _matvec(self.J, w)
        gyro = _cross(w, Jw)
        # J (Ω^ RᵀR_d Ω_d − RᵀR_d Ω̇_d)
        transport = _matvec(self.J, tuple(a - b for a, b in zip(_cross(w, wd_b), _matvec(Et, wd_dot))))
        M = tuple(-self.kR[i] * eR[i] - self.kW[i] * eW[i] + gyro[i] - transport[i] for i in range(3))
        return Wrench(thrust, M, q_d)


@dataclass(frozen=True)
class PidParams(Validated):
    mass_kg: float = param("vehicle mass (hover thrust)", "kg", lo=0.0, lo_open=True, hi=100.0)
    gravity_mps2: float = param("g", "m/s²", lo=0.0, lo_open=True, hi=1000.0)
    pos_p: Vec3 = param("position P: velocity setpoint per position error", "1/s", lo=0.0, lo_open=True, hi=1000000.0)
    vel_p: Vec3 = param("velocity P: acceleration per velocity error", "1/s", lo=0.0, lo_open=True, hi=1000000.0)
    vel_i: Vec3 = param("velocity I", "1/s²", lo=0.0, hi=1000000.0)
    vel_d: Vec3 = param("velocity D (on the measured velocity)", "", lo=0.0, hi=1000.0)
    vel_i_max_mps2: float = param("bound of the velocity integral", "m/s²", lo=0.0, hi=1000.0)
    att_p: Vec3 = param("attitude P: rate setpoint per attitude error", "1/s", lo=0.0, lo_open=True, hi=1000000.0)
    rate_p: Vec3 = param("rate P: torque per rate error", "N·m·s/rad", lo=0.0, lo_open=True, hi=1000.0)
    rate_i: Vec3 = param("rate I", "N·m/rad", lo=0.0, hi=1000.0)
    rate_d: Vec3 = param("rate D (on the measured rate)", "N·m·s²/rad", lo=0.0, hi=1000.0)
    rate_i_max_nm: float = param("bound of the rate integral", "N·m", lo=0.0, hi=100.0)
    rate_max_rps: Vec3 = param("rate setpoint limit", "rad/s", lo=0.0, lo_open=True, hi=1000.0)
    tilt_max_rad: float = param("largest commanded tilt", "rad", lo=0.05, hi=1.4)
    thrust_max_n: float = param("collective thrust ceiling", "N", lo=0.0, lo_open=True, hi=1000.0)
    attitude_construction: str = param("attitude setpoint from the thrust vector and the heading: 'heading' or "
                                       "'tilt_yaw' (flatness.CONSTRUCTIONS)", choices=tuple(flatness.CONSTRUCTIONS))


class CascadedPid:
    name = "cascaded_pid"

    def __init__(self, p: PidParams):
        self.p = p
        self.reset()

    def reset(self) -> None:
        self._vi = [0.0, 0.0, 0.0]
        self._ri = [0.0, 0.0, 0.0]
        self._last_v = None
        self._last_w = None

    def step(self, s: State, target: Target, dt_s: float) -> Wrench:
        p = self.p
        if target.attitude is not None:
            q_d, w_ff, thrust = target.attitude.q_enu_flu, target.attitude.omega_flu, target.attitude.thrust_n
        else:
            ref = target.point
            v_sp = [ref.vel_enu[i] + p.pos_p[i] * (ref.pos_enu[i] - s.pos_enu[i]) for i in range(3)]
            dv = [0.0, 0.0, 0.0] if self._last_v is None or dt_s <= 0 else \
                [(s.vel_enu[i] - self._last_v[i]) / dt_s for i in range(3)]
            self._last_v = s.vel_enu
            acc = []
            for i in range(3):
                e = v_sp[i] - s.vel_enu[i]
                self._vi[i] = min(p.vel_i_max_mps2, max(-p.vel_i_max_mps2, self._vi[i] + p.vel_i[i] * e * dt_s))
                acc.append(ref.acc_enu[i] + p.vel_p[i] * e + self._vi[i] - p.vel_d[i] * dv[i])
            f = flatness.limit_specific_force((acc[0], acc[1], acc[2] + p.gravity_mps2), p.gravity_mps2, p.tilt_max_rad)
            q_d, _ = flatness.CONSTRUCTIONS[p.attitude_construction](f, ref.yaw_rad)
            w_ff = (0.0, 0.0, ref.yaw_rate_rps)
            zb = qt.rotate(s.q_enu_flu, (0.0, 0.0, 1.0))
            thrust = min(p.thrust_max_n, max(0.0, p.mass_kg * sum(a * b for a, b in zip(f, zb))))
        # attitude P on the quaternion error, the short way (PX4 AttitudeControl)
        qe = qt.mul(qt.conj(s.q_enu_flu), q_d)
        sgn = 1.0 if qe[0] >= 0.0 else -1.0
        w_sp = [w_ff[i] + 2.0 * sgn * qe[1 + i] * p.att_p[i] for i in range(3)]
        w_sp = [min(m, max(-m, v)) for v, m in zip(w_sp, p.rate_max_rps)]
        dw = [0.0, 0.0, 0.0] if self._last_w is None or dt_s <= 0 else \
            [(s.omega_flu[i] - self._last_w[i]) / dt_s for i in range(3)]
        self._last_w = s.omega_flu
        tq = []
        for i in range(3):
            e = w_sp[i] - s.omega_flu[i]
            self._ri[i] = min(p.rate_i_max_nm, max(-p.rate_i_max_nm, self._ri[i] + p.rate_i[i] * e * dt_s))
            tq.append(p.rate_p[i] * e + self._ri[i] - p.rate_d[i] * dw[i])
        return Wrench(thrust, (tq[0], tq[1], tq[2]), q_d)


class PaperSosm:
    """The paper's controller as written (eqs. 7–20, 38, 44): regulation to the reference position
    with q_d = 1 (yaw 0); the reference's velocity and acceleration are not used (eq. 38 damps
    velocity, not velocity error). Attitude targets (the loop) as in Sec. III-C."""

    name = "sosm_paper"

    def __init__(self, gains: SosmGains):
        self.sosm = SosmController(gains)

    def reset(self) -> None:
        self.sosm.reset()

    def step(self, s: State, target: Target, dt_s: float) -> Wrench:
        meas = Measurement(frames.vec_i_from_enu(s.pos_enu), frames.vec_i_from_enu(s.vel_enu),
                           frames.q_ia_from_q_enu_flu(s.q_enu_flu), frames.vec_a_from_flu(s.omega_flu))
        if target.attitude is not None:
            a = target.attitude
            ref = Reference(meas.pos_i, frames.q_ia_from_q_enu_flu(a.q_enu_flu), frames.vec_a_from_flu(a.omega_flu),
                            False, target.segment)
        else:
            ref = Reference(frames.vec_i_from_enu(target.point.pos_enu), qt.IDENTITY, (0.0, 0.0, 0.0), True,
                            target.segment)
        out = self.sosm.step(meas, ref, dt_s)
        return Wrench(out.thrust_n, frames.vec_flu_from_a(out.torque_a), frames.q_enu_flu_from_q_ia(ref.q_id),
                      {"q0e": out.q0e, "sigma": out.sigma})
