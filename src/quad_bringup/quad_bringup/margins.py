"""Stability margins of a gain set at a given controller rate, latency and motor lag.

The sampled closed loop (plant RK4 + motor lag + latency + the SOSM law at the sample rate) is
linearised about hover by central finite differences of its one-period map, using the real cores:
``RigidBodyPlant``, ``MotorSet`` and ``SosmController`` (tracking mode: ``TrackingSosm``, and its
delay compensation ``predictor.Compensated`` when the file enables it). The latency between a
capture and the command's effect is the motion capture's plus the radio's (``link_latency_s``); a
compensated law keeps its own configured delays, so the delay margin is the latency it tolerates
beyond what it was told. The loop is stable when every eigenvalue
of that map lies inside the unit circle; each eigenvalue λ maps to a continuous pole ln(λ)/T whose
damping ratio is reported.

Not in the linear model: jitter and loss of the radio (it holds a fixed latency), the sgn(S_q) integral (γ is set to ~0; discontinuous, of amplitude γ, and
checked in the closed-loop flights instead), S_d (it has decayed), noise and saturation.

Margins:
* gain margin: the range of factors on K_d (attitude loop) and on the position gains
  (k1, k2, k̄1, k̄2) over which the loop stays stable;
* delay margin: how much latency can be added before it goes unstable.
"""
from __future__ import annotations

import cmath
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from quad_sim_node.motors import MotorParams, MotorSet
from quad_sim_node.rigid_body import PlantState, RigidBodyPlant
from quad_sim_node.vehicle import VehicleParams
from quad_sosm_control import frames
from quad_sosm_control.gains import SosmGains
from quad_sosm_control.control_api import State, Target
from quad_sosm_control.flatness import FlatPoint
from quad_sosm_control.predictor import Compensated, Predictor
from quad_sosm_control.sosm import Measurement, Reference, SosmController
from quad_sosm_control.tracking import TrackingParams, TrackingSosm

HOVER_POS = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class LoopSpec:
    rate_hz: float
    latency_s: float                # motion capture: capture to controller
    vehicle: VehicleParams
    motors: MotorParams
    link_latency_s: float = 0.0     # radio: controller to vehicle


class SampledLoop:
    """x = [plant (13), motor thrusts (4), the last commands sent (4 motor commands each, oldest first;
    the last n_pending + 1 of them still act or are in flight), and with delay compensation the
    predictor's memory: its motor estimate (T, τ) at the previous capture (4), and with its observer
    the previous sample (13), η (1) and d (3)]."""

    def __init__(self, spec: LoopSpec, gains: SosmGains, tracking: TrackingParams | None = None):
        self.spec = spec
        self.gains = dataclasses.replace(gains, gamma_diag=(1e-12, 1e-12, 1e-12))
        # tracking mode: its position integral is a state this map does not carry; off, like γ
        self.tracking = None if tracking is None else dataclasses.replace(tracking, ki_diag=(0.0, 0.0, 0.0))
        self.T = 1.0 / spec.rate_hz
        self.n_sub = max(1, math.ceil(self.T / 0.001 - 1e-9))
        self.dt = self.T / self.n_sub
        lat_steps = int(round((spec.latency_s + spec.link_latency_s) / self.dt))
        self.n_pending, self.r_steps = divmod(lat_steps, self.n_sub)
        self.latency_s = lat_steps * self.dt
        self.ms = MotorSet(spec.motors)
        hover = spec.vehicle.hover_thrust_n
        self.u_hover = self.ms.wrench_to_motor_commands(hover, (0.0, 0.0, 0.0))
        pp = None if tracking is None else tracking.predictor
        self.compensated = pp is not None and (pp.enabled or pp.motor_lead_gain_max > 1.0)
        self.observer = self.compensated and pp.enabled and pp.disturbance_observer
        self.n_hist = self.n_pending + 1
        if self.compensated:
            # the commands the predictor believes act from the previous capture on: sent at −kT + mocap
            # latency, in effect D later
            self.effect_delay_s = pp.mocap_latency_s + pp.link_latency_s + pp.act_time_s
            self.n_hist = max(self.n_hist, math.ceil(self.effect_delay_s / self.T - 1e-9) + 2)
        self.n_mem = (4 if self.compensated else 0) + (17 if self.observer else 0)
        self.n_x = 13 + 4 + 4 * self.n_hist + self.n_mem

    def equilibrium(self) -> np.ndarray:
        hover = [*HOVER_POS, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0]
        mem = [self.spec.vehicle.hover_thrust_n, 0.0, 0.0, 0.0] if self.compensated else []
        if self.observer:
            mem += [*hover, 1.0, 0.0, 0.0, 0.0]
        return np.array([*hover, *self.u_hover, *(self.u_hover * self.n_hist), *mem], dtype=float)

    def _history(self, x: np.ndarray) -> list[list[float]]:
        return [list(x[17 + 4 * i: 21 + 4 * i]) for i in range(self.n_hist)]

    def _control(self, x: np.ndarray) -> list[float]:
        if self.tracking is not None:
            return self._control_tracking(x)
        c = SosmController(self.gains)
        ref = Reference(frames.vec_i_from_enu(HOVER_POS), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, 0)
        level = Measurement(frames.vec_i_from_enu(HOVER_POS), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        c.step(level, ref, 0.0)          # t0 at the equilibrium: S(t0) = 0, so S_d = 0 afterwards
        s = PlantState(tuple(x[0:3]), tuple(x[3:6]), tuple(x[6:10]), tuple(x[10:13]))
        m = Measurement(frames.vec_i_from_enu(s.pos_w), frames.vec_i_from_enu(s.vel_w),
                        frames.q_ia_from_q_enu_flu(s.q_wb), frames.vec_a_from_flu(s.omega_b))
        out = c.step(m, ref, self.T)
        return self.ms.wrench_to_motor_commands(out.thrust_n, frames.vec_flu_from_a(out.torque_a))

    def _control_tracking(self, x: np.ndarray) -> list[float]:
        c = TrackingSosm(self.gains, self.tracking)
        target = Target(FlatPoint(HOVER_POS))
        c.step(State(HOVER_POS, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), target, 0.0)   # t0
        s = State(tuple(x[0:3]), tuple(x[3:6]), tuple(x[6:10]), tuple(x[10:13]))
        if not self.compensated:
            w = c.step(s, target, self.T)
            return self.ms.wrench_to_motor_commands(w.thrust_n, w.torque_flu)
        # The predictor's memory at this capture (t = 0): its motor estimate at the previous one (−T), the
        # commands sent at the last captures −kT (k = n_hist … 1) with the effect instants it believes,
        # and (observer) the previous sample and the estimates η, d.
        g, pp = self.gains, self.tracking.predictor
        pred = Predictor(pp, g.mass_kg, g.gravity_mps2)
        rows = self.ms._rows
        wrench = [tuple(sum(r[j] * u[j] for j in range(4)) for r in rows) for u in self._history(x)]
        n = self.n_hist
        m = x[17 + 4 * n:]
        prev, eta, d = None, 1.0, (0.0, 0.0, 0.0)
        if self.observer:
            prev = (State(tuple(m[4:7]), tuple(m[7:10]), tuple(m[10:14]), tuple(m[14:17])), -self.T)
            eta, d = float(m[17]), tuple(m[18:21])
        pred.load(-self.T, tuple(m[0:4]), [-(n - i) * self.T + self.effect_delay_s for i in range(n)], wrench,
                  prev, eta, d)
        comp = Compensated(c, pred)
        w = comp.step(s, target, self.T, stamp_s=0.0)
        comp.record(w.thrust_n, w.torque_flu, pp.mocap_latency_s)
        self._memory_next = list(pred.motor_at(0.0))
        if self.observer:
            self._memory_next += [*x[0:13], pred.thrust_efficiency, *pred.disturbance_mps2]
        return self.ms.wrench_to_motor_commands(w.thrust_n, w.torque_flu)

    def step(self, x: np.ndarray) -> np.ndarray:
        """One sample period from a capture instant to the next."""
        u_new = self._control(x)
        hist = self._history(x)
        queue = hist[self.n_hist - self.n_pending - 1:]            # queue[0] applies now
        plant = RigidBodyPlant(self.spec.vehicle, self.dt,
                               PlantState((x[0], x[1], x[2] + 1e3), tuple(x[3:6]), tuple(x[6:10]), tuple(x[10:13])))
        ms = MotorSet(self.spec.motors)
        ms.thrust_n = list(x[13:17])
        queue.append(u_new)
        for k in range(self.n_sub):
            if k == self.r_steps:
                queue.pop(0)
            ms.command_n = queue[0]
            ms.step(self.dt)
            thrust, torque = ms.wrench()
            plant.step(thrust, torque)
        s = plant.state
        extra = self._memory_next if self.compensated else []
        return np.array([s.pos_w[0], s.pos_w[1], s.pos_w[2] - 1e3, *s.vel_w, *s.q_wb, *s.omega_b, *ms.thrust_n,
                         *[v for u in hist[1:] + [u_new] for v in u], *extra], dtype=float)

    def jacobian(self, eps: float = 1e-6) -> np.ndarray:
        x0 = self.equilibrium()
        jac = np.zeros((self.n_x, self.n_x))
        for i in range(self.n_x):
            d = np.zeros(self.n_x)
            d[i] = eps
            jac[:, i] = (self.step(x0 + d) - self.step(x0 - d)) / (2 * eps)
        return jac

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.jacobian())


def analyse(spec: LoopSpec, gains: SosmGains, tracking: TrackingParams | None = None) -> dict:
    loop = SampledLoop(spec, gains, tracking)
    lam = loop.poles()
    rho = float(np.max(np.abs(lam)))
    zetas = []
    for z in lam:
        if abs(z) < 1e-6 or abs(z - 1) < 1e-9:
            continue
        s = cmath.log(z) / loop.T
        if abs(s) > 1e-9:
            zetas.append((-s.real / abs(s), abs(s)))
    osc = [(zt, wn) for zt, wn in zetas if zt < 0.999]
    worst = min(osc) if osc else (1.0, 0.0)
    return {"rate_hz": spec.rate_hz, "latency_s": loop.latency_s, "mocap_latency_s": spec.latency_s,
            "link_latency_s": spec.link_latency_s, "compensated": loop.compensated,
            "motor_time_constant_s": spec.motors.time_constant_s,
            "spectral_radius": rho, "stable": rho < 1.0, "min_damping_ratio": float(worst[0]),
            "least_damped_natural_freq_hz": float(worst[1] / (2 * math.pi))}


def _stable(spec, gains, tracking=None) -> bool:
    return analyse(spec, gains, tracking)["spectral_radius"] < 1.0


def _scale_search(pred, hi_limit=64.0, iters=12) -> tuple[float, float]:
    """Smallest and largest factor c (in [1/hi_limit, hi_limit]) with pred(c) true, by bisection in log c."""
    def edge(a, b):  # pred(a) true, pred(b) false
        for _ in range(iters):
            m = math.sqrt(a * b)
            a, b = (m, b) if pred(m) else (a, m)
        return a
    up = hi_limit if pred(hi_limit) else edge(1.0, hi_limit)
    down = 1.0 / hi_limit if pred(1.0 / hi_limit) else edge(1.0, 1.0 / hi_limit)
    return down, up


def margins(spec: LoopSpec, gains: SosmGains, tracking: TrackingParams | None = None) -> dict:
    """Paper mode (``tracking`` None): position gains = k1, k2, k̄1, k̄2 of eq. 38; tracking mode:
    K_p and K_v of the position loop."""
    res = analyse(spec, gains, tracking)
    res["mode"] = "paper" if tracking is None else "tracking"
    if not res["stable"]:
        res.update(kd_factor_range=None, position_gain_factor_range=None, delay_margin_s=0.0)
        return res
    res["kd_factor_range"] = _scale_search(
        lambda c: _stable(spec, dataclasses.replace(gains, kd_diag=tuple(c * k for k in gains.kd_diag)), tracking))
    if tracking is None:
        res["position_gain_factor_range"] = _scale_search(
            lambda c: _stable(spec, dataclasses.replace(gains, k1=c * gains.k1, k2=c * gains.k2,
                                                        k1_bar=c * gains.k1_bar, k2_bar=c * gains.k2_bar)))
    else:
        res["position_gain_factor_range"] = _scale_search(
            lambda c: _stable(spec, gains, dataclasses.replace(tracking, kp_diag=tuple(c * k for k in tracking.kp_diag),
                                                               kv_diag=tuple(c * k for k in tracking.kv_diag))))
    res["delay_margin_s"] = delay_margin(spec, gains, tracking)
    return res


def delay_margin(spec: LoopSpec, gains: SosmGains, tracking: TrackingParams | None = None, hi: float = 0.2,
                 iters: int = 10) -> float:
    """The latency that can be added to ``spec``'s (capture to effect; a compensated law is not told)
    with the loop still stable, by bisection to hi / 2^iters; 0 if it is not stable to begin with."""
    if not _stable(spec, gains, tracking):
        return 0.0
    if _stable(dataclasses.replace(spec, latency_s=spec.latency_s + hi), gains, tracking):
        return hi
    lo = 0.0
    for _ in range(iters):
        m = 0.5 * (lo + hi)
        lo, hi = (m, hi) if _stable(dataclasses.replace(spec, latency_s=spec.latency_s + m), gains, tracking) \
            else (lo, m)
    return lo
