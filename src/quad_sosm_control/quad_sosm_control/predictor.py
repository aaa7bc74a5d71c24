"""Delay compensation: the state the vehicle will be in when the command now being computed takes
effect, and a bounded lead for the motors' lag. World ENU, body FLU, SI; times on the stamp clock.

Between a motion-capture capture at t_c and the thrust that answers it lie the capture's latency
(mocap → controller), the radio's (controller → vehicle), the command's time to act, and the motors'
first-order lag; the command is then held for a sample interval. A law fed the measured sample acts
on a state ~50 ms old (at 75 Hz with a 25 ms radio: ~20° of phase at 1 Hz). ``Predictor``:

* keeps the commands already sent, each with the instant it takes effect (sent + link latency +
  act time), and a model of the motors' output (first-order lag τ_m on the body wrench, exact
  exponential between the instants a command changes);
* ``predict``: from the last accepted sample, integrates the rigid body (the model: m and g of the
  law, the full J of ``model_inertia_flu_kgm2``; RK4 with the motor output held over each step,
  thrust ≥ 0, a ground plane) under those commands
  over the horizon H = mocap latency + link latency + act time + half the sample interval, bounded by
  ``horizon_max_s`` (a wrong model errs with H²: a 30 % mass error is a 0.3 g acceleration error);
* a disturbance estimate (``disturbance_observer``): the acceleration the model misses — a mass or
  thrust-calibration error, wind — from each sample against the previous one propagated, low-passed;
  along the thrust it is an efficiency η (actual over modelled thrust), across it an acceleration d;
  the prediction includes both, and ``Compensated`` divides the law's thrust by η and takes d off the
  law's feed-forward acceleration, so that a law with no model of the error acts as if the model
  were right;
* ``lead``: the command that brings the modelled motor output from where it will be when the command
  arrives to the law's wrench within one sample interval, u = w_m + g (w − w_m) with
  g = min(g_max, 1/(1 − e^{−T/τ_m})) (dead-beat on the model; g_max = 1: no lead).

Written here, in the controller's package, independently of the plant (``quad_sim_node``): a sign
error shared by both would cancel. ``Compensated`` wraps any ``control_api.Controller`` with it (the
tracking SOSM, Lee SE(3), the cascaded PID): the law then sees the predicted state and the reference
at the predicted instant (``lookahead_s``).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from quad_common.config import Validated, param

from .control_api import State, Target, Wrench
from .flatness import FlatPoint
from .quaternion import Vec3

Wrench4 = tuple[float, float, float, float]     # (T [N], τ_x, τ_y, τ_z [N·m] body FLU)


@dataclass(frozen=True)
class PredictorParams(Validated):
    """The delays, the vehicle model and the bounds of the delay compensation."""

    enabled: bool = param("predict the state at the instant the command takes effect (false: the law acts on "
                          "the measured sample)")
    mocap_latency_s: float = param("motion capture: capture to controller", "s", lo=0.0, hi=0.2)
    link_latency_s: float = param("radio: controller to vehicle, one way (a measured value replaces it)", "s",
                                  lo=0.0, hi=0.3)
    use_measured_link_latency: bool = param("take the bridge's measured one-way latency (vehicle_state."
                                            "link_latency_s, TIMESYNC RTT / 2) in place of link_latency_s once it "
                                            "reports one")
    act_time_s: float = param("from the command's arrival to its effect, besides the motor lag (ESC update)", "s",
                              lo=0.0, hi=0.05)
    horizon_max_s: float = param("the prediction horizon is cut to this (a model error grows with its square)",
                                 "s", lo=0.0, hi=0.2)
    step_s: float = param("integration step of the prediction (RK4)", "s", lo=1e-4, hi=0.01)
    model_inertia_flu_kgm2: tuple[float, ...] = param(
        "inertia tensor about the centre of mass, body FLU, row-major, that the prediction and the Ω̇_d "
        "feed-forward assume", "kg·m²", lo=-10.0, hi=10.0)
    motor_time_constant_s: float = param("first-order lag of the motors that the prediction and the lead assume",
                                         "s", lo=0.0, hi=0.2)
    motor_lead_gain_max: float = param("bound g_max of the motor-lag lead u = w_m + g (w − w_m) (1: no lead)", "",
                                       lo=1.0, hi=5.0)
    disturbance_observer: bool = param("estimate what the model misses from each sample against the previous one "
                                       "propagated: along the thrust, a thrust efficiency η (mass or thrust-curve "
                                       "error); across it, an acceleration d (wind); predict with both, divide the "
                                       "law's thrust by η and take d off its feed-forward acceleration")
    disturbance_tau_s: float = param("time constant of the estimate of d (noise against lag)", "s", lo=0.01, hi=5.0)
    disturbance_max_mps2: float = param("bound on each axis of d", "m/s²", lo=0.0, hi=20.0)
    thrust_efficiency_tau_s: float = param("time constant of the estimate of η", "s", lo=0.01, hi=20.0)
    thrust_efficiency_bound: float = param("η is kept within [1/this, this]", "", lo=1.0, hi=3.0)

    def _validate(self) -> None:
        j = self.model_inertia_flu_kgm2
        if len(j) != 9:
            self._fail("model_inertia_flu_kgm2", f"must have 9 values (3x3 row-major), has {len(j)}")
        m = np.array(j, dtype=float).reshape(3, 3)
        if not np.allclose(m, m.T, rtol=0.0, atol=1e-12 * float(np.max(np.abs(m)))):
            self._fail("model_inertia_flu_kgm2", "must be symmetric")
        if np.linalg.eigvalsh(m)[0] <= 0.0:
            self._fail("model_inertia_flu_kgm2", "must be positive definite")

    @property
    def inertia(self) -> tuple[Vec3, Vec3, Vec3]:
        j = self.model_inertia_flu_kgm2
        return ((j[0], j[1], j[2]), (j[3], j[4], j[5]), (j[6], j[7], j[8]))


class Predictor:
    """Command history, motor model and rigid-body prediction (see the module docstring)."""

    def __init__(self, params: PredictorParams, mass_kg: float, gravity_mps2: float,
                 ground_z_enu_m: float = -math.inf):
        self.mass_kg, self.gravity_mps2, self.ground_z = mass_kg, gravity_mps2, ground_z_enu_m
        self.set_params(params)
        self.measured_link_latency_s: float | None = None
        self.reset()

    def set_params(self, params: PredictorParams) -> None:
        """Swap the parameters between two samples; the memory is kept."""
        self.params = params
        self._j = tuple(float(v) for v in params.model_inertia_flu_kgm2)                 # row-major
        self._jinv = tuple(float(v) for v in np.linalg.inv(np.array(params.inertia)).ravel())

    def reset(self) -> None:
        """Forget the commands sent (a new flight)."""
        self._eff: list[float] = []          # effect instants, increasing
        self._cmd: list[Wrench4] = []
        self._t_m = -math.inf               # instant of the motor estimate
        self._w_m: Wrench4 = (0.0, 0.0, 0.0, 0.0)
        self._prev: tuple[State, float] | None = None
        self.disturbance_mps2: Vec3 = (0.0, 0.0, 0.0)     # d: acceleration the model misses, world ENU
        self.thrust_efficiency = 1.0                       # η: actual over modelled thrust

    # --- delays -------------------------------------------------------------------------------
    @property
    def link_latency_s(self) -> float:
        m = self.measured_link_latency_s
        return self.params.link_latency_s if m is None else m

    def set_measured_link_latency(self, latency_s: float | None) -> bool:
        """The link's measured one-way latency replaces the configured one (None: back to it);
        refused (False) unless finite and within the parameter's range."""
        if latency_s is not None and not (math.isfinite(latency_s) and 0.0 <= latency_s <= 0.3):
            return False
        self.measured_link_latency_s = latency_s
        return True

    @property
    def effect_delay_s(self) -> float:
        """Capture to the instant its command takes effect."""
        p = self.params
        return p.mocap_latency_s + self.link_latency_s + p.act_time_s

    def horizon_s(self, dt_s: float) -> float:
        """How far ahead of the sample the law acts: to the middle of the command's hold, bounded."""
        if not self.params.enabled:
            return 0.0
        return min(self.params.horizon_max_s, self.effect_delay_s + 0.5 * dt_s)

    # --- commands and the motor model ---------------------------------------------------------
    def record(self, thrust_n: float, torque_flu: Vec3, sent_s: float) -> None:
        """A command as it was sent (after any limits), at ``sent_s`` on the stamp clock. The motor
        estimate is committed to the capture this command answers (what is older is folded into it), so
        the history stays as short as the delay, also while nothing is predicted (on the ground)."""
        self.motor_at(sent_s - self.params.mocap_latency_s)
        t = sent_s + self.link_latency_s + self.params.act_time_s
        if self._eff and t < self._eff[-1]:
            t = self._eff[-1]                 # a link does not reorder (a shorter latency estimate)
        if not self._eff:
            # first command: the motors are taken to be at it (the vehicle was holding it)
            self._w_m, self._t_m = (thrust_n, *torque_flu), t
        self._eff.append(t)
        self._cmd.append((thrust_n, torque_flu[0], torque_flu[1], torque_flu[2]))

    def _lag(self, w: Wrench4, u: Wrench4, dt_s: float) -> Wrench4:
        tau = self.params.motor_time_constant_s
        if tau <= 0.0:
            return u
        k = 1.0 - math.exp(-dt_s / tau)
        return (w[0] + (u[0] - w[0]) * k, w[1] + (u[1] - w[1]) * k, w[2] + (u[2] - w[2]) * k,
                w[3] + (u[3] - w[3]) * k)

    def _active(self, t: float) -> int:
        """Index of the command in effect at t (-1: none yet)."""
        return bisect.bisect_right(self._eff, t + 1e-12) - 1

    def _motor_from(self, w: Wrench4, t_from: float, t_to: float) -> Wrench4:
        """The modelled motor output advanced from t_from to t_to: exact between command changes."""
        i = self._active(t_from)
        t = t_from
        while t < t_to:
            change = self._eff[i + 1] if i + 1 < len(self._eff) else math.inf
            t_next = min(t_to, change)
            if i >= 0:
                w = self._lag(w, self._cmd[i], t_next - t)
            t = t_next
            if t_next == change:
                i += 1
        return w

    def motor_at(self, t_s: float) -> Wrench4:
        """Commit the motor estimate to ``t_s`` (no earlier than the last commit) and drop the
        commands that no longer matter."""
        if not self._eff or t_s <= self._t_m:
            return self._w_m
        self._w_m = self._motor_from(self._w_m, self._t_m, t_s)
        self._t_m = t_s
        i = self._active(t_s)
        if i > 0:
            del self._eff[:i], self._cmd[:i]
        return self._w_m

    # --- prediction ---------------------------------------------------------------------------
    def _deriv(self, x: list[float], thrust: float, tau: Vec3, d: Vec3) -> tuple[float, ...]:
        px, py, pz, vx, vy, vz, w, i, j, k, ox, oy, oz = x
        # v̇ = T R(q) e_z / m − g e_z + d;  R(q) e_z = (2(ik + wj), 2(jk − wi), w² − i² − j² + k²)
        a = thrust / self.mass_kg
        ax = a * 2.0 * (i * k + w * j) + d[0]
        ay = a * 2.0 * (j * k - w * i) + d[1]
        az = a * (w * w - i * i - j * j + k * k) - self.gravity_mps2 + d[2]
        # q̇ = ½ q ⊗ (0, Ω)
        dw = -0.5 * (i * ox + j * oy + k * oz)
        di = 0.5 * (w * ox + j * oz - k * oy)
        dj = 0.5 * (w * oy + k * ox - i * oz)
        dk = 0.5 * (w * oz + i * oy - j * ox)
        # J Ω̇ = τ − Ω × J Ω
        m = self._j
        hx = m[0] * ox + m[1] * oy + m[2] * oz
        hy = m[3] * ox + m[4] * oy + m[5] * oz
        hz = m[6] * ox + m[7] * oy + m[8] * oz
        rx = tau[0] - (oy * hz - oz * hy)
        ry = tau[1] - (oz * hx - ox * hz)
        rz = tau[2] - (ox * hy - oy * hx)
        n = self._jinv
        return (vx, vy, vz, ax, ay, az, dw, di, dj, dk, n[0] * rx + n[1] * ry + n[2] * rz,
                n[3] * rx + n[4] * ry + n[5] * rz, n[6] * rx + n[7] * ry + n[8] * rz)

    def _rk4(self, x: list[float], thrust: float, tau: Vec3, h: float, d: Vec3) -> list[float]:
        """One RK4 step of ``_deriv``, fused: the same operations in the same order (bit-identical to
        evaluating ``_deriv`` at x, x + h/2 k1, x + h/2 k2, x + h k3), without the per-stage lists and
        zips, which were most of the prediction's cost (issue 14). Positions enter no derivative, so
        the stages carry only velocity, attitude and rate; ``_deriv`` stays the readable reference
        (test_predictor compares the two)."""
        m0, m1, m2, m3, m4, m5, m6, m7, m8 = self._j
        n0, n1, n2, n3, n4, n5, n6, n7, n8 = self._jinv
        a = thrust / self.mass_kg
        a2 = a * 2.0                      # _deriv's a * 2.0 * (...) is (a * 2.0) * (...)
        grav = self.gravity_mps2
        d0, d1, d2 = d
        t0, t1, t2 = tau

        def f(vx, vy, vz, w, i, j, k, ox, oy, oz):
            # _deriv without the position part (its derivative is the velocity itself)
            hx = m0 * ox + m1 * oy + m2 * oz
            hy = m3 * ox + m4 * oy + m5 * oz
            hz = m6 * ox + m7 * oy + m8 * oz
            rx = t0 - (oy * hz - oz * hy)
            ry = t1 - (oz * hx - ox * hz)
            rz = t2 - (ox * hy - oy * hx)
            return (a2 * (i * k + w * j) + d0, a2 * (j * k - w * i) + d1,
                    a * (w * w - i * i - j * j + k * k) - grav + d2,
                    -0.5 * (i * ox + j * oy + k * oz), 0.5 * (w * ox + j * oz - k * oy),
                    0.5 * (w * oy + k * ox - i * oz), 0.5 * (w * oz + i * oy - j * ox),
                    n0 * rx + n1 * ry + n2 * rz, n3 * rx + n4 * ry + n5 * rz, n6 * rx + n7 * ry + n8 * rz)

        px, py, pz, vx, vy, vz, w, i, j, k, ox, oy, oz = x
        hh = 0.5 * h                      # _rk4's 0.5 * h * b is (0.5 * h) * b
        # stage derivatives as named locals (unpacked: no indexing): u = velocity, q = attitude, r = rate
        ux1, uy1, uz1, qw1, qi1, qj1, qk1, rx1, ry1, rz1 = f(vx, vy, vz, w, i, j, k, ox, oy, oz)
        vx2, vy2, vz2 = vx + hh * ux1, vy + hh * uy1, vz + hh * uz1
        ux2, uy2, uz2, qw2, qi2, qj2, qk2, rx2, ry2, rz2 = f(
            vx2, vy2, vz2, w + hh * qw1, i + hh * qi1, j + hh * qj1, k + hh * qk1,
            ox + hh * rx1, oy + hh * ry1, oz + hh * rz1)
        vx3, vy3, vz3 = vx + hh * ux2, vy + hh * uy2, vz + hh * uz2
        ux3, uy3, uz3, qw3, qi3, qj3, qk3, rx3, ry3, rz3 = f(
            vx3, vy3, vz3, w + hh * qw2, i + hh * qi2, j + hh * qj2, k + hh * qk2,
            ox + hh * rx2, oy + hh * ry2, oz + hh * rz2)
        vx4, vy4, vz4 = vx + h * ux3, vy + h * uy3, vz + h * uz3
        ux4, uy4, uz4, qw4, qi4, qj4, qk4, rx4, ry4, rz4 = f(
            vx4, vy4, vz4, w + h * qw3, i + h * qi3, j + h * qj3, k + h * qk3,
            ox + h * rx3, oy + h * ry3, oz + h * rz3)
        h6 = h / 6.0                      # h / 6.0 * (b + 2c + 2d + e), left to right
        qw = w + h6 * (qw1 + 2.0 * qw2 + 2.0 * qw3 + qw4)
        qi = i + h6 * (qi1 + 2.0 * qi2 + 2.0 * qi3 + qi4)
        qj = j + h6 * (qj1 + 2.0 * qj2 + 2.0 * qj3 + qj4)
        qk = k + h6 * (qk1 + 2.0 * qk2 + 2.0 * qk3 + qk4)
        nq = math.sqrt(qw * qw + qi * qi + qj * qj + qk * qk)
        return [px + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4), py + h6 * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4),
                pz + h6 * (vz + 2.0 * vz2 + 2.0 * vz3 + vz4),
                vx + h6 * (ux1 + 2.0 * ux2 + 2.0 * ux3 + ux4), vy + h6 * (uy1 + 2.0 * uy2 + 2.0 * uy3 + uy4),
                vz + h6 * (uz1 + 2.0 * uz2 + 2.0 * uz3 + uz4),
                qw / nq, qi / nq, qj / nq, qk / nq,
                ox + h6 * (rx1 + 2.0 * rx2 + 2.0 * rx3 + rx4), oy + h6 * (ry1 + 2.0 * ry2 + 2.0 * ry3 + ry4),
                oz + h6 * (rz1 + 2.0 * rz2 + 2.0 * rz3 + rz4)]

    def _rk4_reference(self, x: list[float], thrust: float, tau: Vec3, h: float, d: Vec3) -> list[float]:
        """RK4 of ``_deriv`` as written before the fusion: the oracle of ``_rk4`` in test_predictor."""
        f = self._deriv
        k1 = f(x, thrust, tau, d)
        k2 = f([a + 0.5 * h * b for a, b in zip(x, k1)], thrust, tau, d)
        k3 = f([a + 0.5 * h * b for a, b in zip(x, k2)], thrust, tau, d)
        k4 = f([a + h * b for a, b in zip(x, k3)], thrust, tau, d)
        y = [a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        n = math.sqrt(y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9])
        y[6] /= n
        y[7] /= n
        y[8] /= n
        y[9] /= n
        return y

    def _rollout(self, s: State, t_s: float, w: Wrench4, duration_s: float) -> State:
        """``s`` at ``t_s`` with the motor output ``w`` there, integrated over ``duration_s`` under the
        commands sent (the last one held) and the disturbance estimate."""
        n = max(1, math.ceil(duration_s / self.params.step_s - 1e-9))
        h = duration_s / n
        x = [*s.pos_enu, *s.vel_enu, *s.q_enu_flu, *s.omega_flu]
        weight = self.mass_kg * self.gravity_mps2
        on_ground = x[2] <= self.ground_z
        i = self._active(t_s)
        d = self.disturbance_mps2
        eta = self.thrust_efficiency
        eff, cmd, last = self._eff, self._cmd, len(self._eff) - 1
        tau = self.params.motor_time_constant_s
        k = 1.0 - math.exp(-h / tau) if tau > 0.0 else 1.0   # _lag's factor over h, the same every step
        for _ in range(n):
            while i < last and eff[i + 1] <= t_s + 1e-12:
                i += 1
            if i >= 0:                        # _lag(w, cmd[i], h), inlined
                u = cmd[i]
                w = u if tau <= 0.0 else (w[0] + (u[0] - w[0]) * k, w[1] + (u[1] - w[1]) * k,
                                          w[2] + (u[2] - w[2]) * k, w[3] + (u[3] - w[3]) * k)
            t_s += h
            thrust = eta * w[0] if w[0] > 0.0 else 0.0
            if on_ground:
                qi, qj = x[7], x[8]
                if thrust * (1.0 - 2.0 * (qi * qi + qj * qj)) + self.mass_kg * d[2] <= weight:
                    continue                  # resting: the ground carries the weight
                on_ground = False
            x = self._rk4(x, thrust, (w[1], w[2], w[3]), h, d)
            if x[2] < self.ground_z:          # touchdown: stopped by the ground
                x[2] = self.ground_z
                x[3] = x[4] = x[5] = x[10] = x[11] = x[12] = 0.0
                on_ground = True
        return State((x[0], x[1], x[2]), (x[3], x[4], x[5]), (x[6], x[7], x[8], x[9]), (x[10], x[11], x[12]))

    def _observe(self, s: State, stamp_s: float) -> None:
        """What the model misses: the previous sample propagated to this one against the measured
        velocity, r = Δv/Δt. Its part along the thrust (body z) is a thrust efficiency error,
        η += k_η (r·z_b) m / T; the rest an acceleration, d += k_d (r − (r·z_b) z_b), kept across z_b;
        each low-passed (k = (1 − e^{−Δt/τ})) and bounded. Only across a gap the prediction could span, off the
        ground, and η only with thrust above 0.3 m g."""
        p, prev = self.params, self._prev
        self._prev = (s, stamp_s)
        if not p.disturbance_observer or prev is None or not self._eff:
            return
        s0, t0 = prev
        dt = stamp_s - t0
        if not 0.0 < dt <= p.horizon_max_s or s.pos_enu[2] <= self.ground_z or s0.pos_enu[2] <= self.ground_z:
            return
        guess = self._rollout(s0, t0, self._w_m, dt)
        r = tuple((v - g) / dt for v, g in zip(s.vel_enu, guess.vel_enu))
        q = s0.q_enu_flu
        zb = (2.0 * (q[1] * q[3] + q[0] * q[2]), 2.0 * (q[2] * q[3] - q[0] * q[1]),
              q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3])
        along = r[0] * zb[0] + r[1] * zb[1] + r[2] * zb[2]
        thrust = self._w_m[0]
        if thrust > 0.3 * self.mass_kg * self.gravity_mps2:
            b = p.thrust_efficiency_bound
            k = 1.0 - math.exp(-dt / p.thrust_efficiency_tau_s)
            self.thrust_efficiency = min(b, max(1.0 / b, self.thrust_efficiency + k * along * self.mass_kg / thrust))
        k = 1.0 - math.exp(-dt / p.disturbance_tau_s)
        d = [di + k * (ri - along * z) for di, ri, z in zip(self.disturbance_mps2, r, zb)]
        # d stays across the thrust: along it, η and d would explain the same motion (a neutral mode)
        dz = d[0] * zb[0] + d[1] * zb[1] + d[2] * zb[2]
        lim = p.disturbance_max_mps2
        self.disturbance_mps2 = tuple(min(lim, max(-lim, di - dz * z)) for di, z in zip(d, zb))

    def predict(self, s: State, stamp_s: float, dt_s: float) -> State:
        """The state at ``stamp_s + horizon_s(dt_s)`` from the sample ``s`` captured at ``stamp_s``,
        under the commands sent so far (the last one held beyond its successors' arrival) and the
        disturbance estimate; ``s`` itself while disabled or before any command was sent."""
        horizon = self.horizon_s(dt_s)
        if horizon <= 0.0 or not self._eff:
            return s
        self._observe(s, stamp_s)
        return self._rollout(s, stamp_s, self.motor_at(stamp_s), horizon)

    # --- the motor-lag lead ---------------------------------------------------------------------
    def lead(self, thrust_n: float, torque_flu: Vec3, stamp_s: float, dt_s: float) -> tuple[float, Vec3]:
        """The command to send for the law's wrench (thrust_n, torque_flu), computed from the sample
        captured at ``stamp_s`` and held for about ``dt_s``."""
        p = self.params
        tau = p.motor_time_constant_s
        if p.motor_lead_gain_max <= 1.0 or tau <= 0.0 or dt_s <= 0.0 or not self._eff:
            return thrust_n, torque_flu
        g = min(p.motor_lead_gain_max, 1.0 / (1.0 - math.exp(-dt_s / tau)))
        t0 = max(stamp_s, self._t_m)
        wm = self._motor_from(self.motor_at(t0), t0, stamp_s + self.effect_delay_s)
        t1, t2, t3 = torque_flu           # u = w_m + g (w − w_m), unrolled (issue 14)
        return (wm[0] + g * (thrust_n - wm[0]),
                (wm[1] + g * (t1 - wm[1]), wm[2] + g * (t2 - wm[2]), wm[3] + g * (t3 - wm[3])))

    def load(self, t_motor_s: float, motor: Wrench4, effects_s: list[float], commands: list[Wrench4],
             previous: tuple[State, float] | None = None, thrust_efficiency: float = 1.0,
             disturbance_mps2: Vec3 = (0.0, 0.0, 0.0)) -> None:
        """Set the whole memory: the motor estimate at ``t_motor_s``, the commands with their effect
        instants (increasing), the previous sample with its stamp and the two estimates. For analyses
        that carry this object's state in a vector (margins)."""
        self._t_m, self._w_m = t_motor_s, tuple(motor)
        self._eff, self._cmd = list(effects_s), [tuple(c) for c in commands]
        self._prev, self.thrust_efficiency, self.disturbance_mps2 = previous, thrust_efficiency, tuple(disturbance_mps2)


class Compensated:
    """A ``control_api.Controller`` acting on the predicted state, with the reference at the predicted
    instant (the harness evaluates the target ``lookahead_s`` ahead), its command led for the motors.
    ``record`` must be given every command actually sent (after any limits)."""

    def __init__(self, inner, predictor: Predictor, name: str | None = None):
        self.inner, self.predictor = inner, predictor
        self.name = name or f"{inner.name}_pred"
        self._t = None
        self._last_stamp = 0.0

    def reset(self) -> None:
        self.inner.reset()
        self.predictor.reset()
        self._t = None

    def lookahead_s(self, dt_s: float) -> float:
        return self.predictor.horizon_s(dt_s)

    def step(self, s: State, target: Target, dt_s: float, stamp_s: float | None = None) -> Wrench:
        """``stamp_s``: the sample's capture instant; without it, the sum of the intervals since reset."""
        if stamp_s is None:
            self._t = 0.0 if self._t is None else self._t + dt_s
            stamp_s = self._t
        self._last_stamp = stamp_s
        pred = self.predictor
        s_pred = pred.predict(s, stamp_s, dt_s)
        d = pred.disturbance_mps2
        if target.attitude is None and d != (0.0, 0.0, 0.0):
            pt = target.point          # built directly: dataclasses.replace costs ~10 µs a pose (issue 14)
            target = Target(FlatPoint(pt.pos_enu, pt.vel_enu, (pt.acc_enu[0] - d[0], pt.acc_enu[1] - d[1],
                                                              pt.acc_enu[2] - d[2]), pt.jerk_enu, pt.yaw_rad,
                                      pt.yaw_rate_rps, pt.snap_enu), target.attitude, target.segment)
        w = self.inner.step(s_pred, target, dt_s)
        thrust, torque = pred.lead(w.thrust_n / pred.thrust_efficiency, w.torque_flu, stamp_s, dt_s)
        return Wrench(thrust, torque, w.q_d_enu_flu, w.info)

    def record(self, thrust_n: float, torque_flu: Vec3, sent_s: float | None = None) -> None:
        """``sent_s`` defaults to the last sample's capture plus the motion capture's latency."""
        if sent_s is None:
            sent_s = self._last_stamp + self.predictor.params.mocap_latency_s
        self.predictor.record(thrust_n, torque_flu, sent_s)
