"""Thrust map: per-motor thrust [N] <-> ESC pulse width [µs].

The calibrated curve of one motor (a general quadratic with a dead band, which fits real rotors
better than k·ω²)::

    x = (u - u_db) / (u_max - u_db)          u: pulse [µs], u_db: end of the dead band
    f(u) = 0                                  for u <= u_db
    f(u) = c + b x + a x²                     for u_db < u <= u_max

with f increasing on (u_db, u_max] (b >= 0, b + 2a >= 0). ``pulse_for`` inverts it; a thrust below
what the motor gives just above the dead band is served by the idle pulse.

ESC endpoints: ``pwm_min_us`` (stopped: disarmed, failsafe), ``pwm_idle_us`` (armed, spinning at
the least), ``pwm_max_us``.

Battery voltage. The curve is measured at ``voltage_ref_v``; at an equal pulse a rotor's speed goes
about with the voltage and its thrust with the speed squared, so the model is

    f(u, V) = f(u) · (V / V_ref)^k                 k = ``voltage_exponent`` (≈ 2; fitted by
                                                    `quadfly calibrate thrust` from stand data)

and a thrust F at the measured V is asked of the curve as F / (V/V_ref)^k. V is clamped to
[``voltage_min_v``, ``voltage_max_v``]: a reading outside is a fault, not a battery.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quad_common.config import Validated, param


@dataclass(frozen=True)
class ThrustMapParams(Validated):
    pwm_min_us: float = param("pulse when disarmed: motors stopped", "µs", lo=500.0, hi=2500.0)
    pwm_idle_us: float = param("least pulse when armed (motors spin)", "µs", lo=500.0, hi=2500.0)
    pwm_max_us: float = param("largest pulse", "µs", lo=500.0, hi=2500.0)
    deadband_us: tuple[float, ...] = param("per motor: pulse at which thrust starts (u_db)", "µs", lo=0.0, hi=3000.0)
    coeff_a_n: tuple[float, ...] = param("per motor: a of c + b x + a x²", "N", lo=-100.0, hi=100.0)
    coeff_b_n: tuple[float, ...] = param("per motor: b", "N", lo=-100.0, hi=100.0)
    coeff_c_n: tuple[float, ...] = param("per motor: c (thrust just above the dead band)", "N", lo=0.0, hi=1000.0)
    voltage_ref_v: float = param("battery voltage at which the curve was measured", "V", lo=1.0, hi=60.0)
    voltage_exponent: float = param("k of thrust ∝ (V/V_ref)^k at equal pulse (0: no voltage scaling)", "",
                                    lo=0.0, hi=4.0)
    voltage_min_v: float = param("least battery voltage believed (lower readings are clamped)", "V",
                                 lo=1.0, hi=60.0)
    voltage_max_v: float = param("largest battery voltage believed (higher readings are clamped)", "V",
                                 lo=1.0, hi=60.0)

    def _validate(self) -> None:
        if not self.pwm_min_us <= self.pwm_idle_us < self.pwm_max_us:
            self._fail("pwm_idle_us", f"must satisfy pwm_min_us {self.pwm_min_us} <= pwm_idle_us < "
                       f"pwm_max_us {self.pwm_max_us}")
        if not self.voltage_min_v <= self.voltage_ref_v <= self.voltage_max_v:
            self._fail("voltage_ref_v", f"must lie in [voltage_min_v {self.voltage_min_v}, voltage_max_v "
                       f"{self.voltage_max_v}]")
        for name in ("deadband_us", "coeff_a_n", "coeff_b_n", "coeff_c_n"):
            if len(getattr(self, name)) != 4:
                self._fail(name, "must have 4 values, one per motor")
        for i in range(4):
            if not self.pwm_min_us <= self.deadband_us[i] < self.pwm_max_us:
                self._fail("deadband_us", f"motor {i + 1}: must lie in [pwm_min_us, pwm_max_us)")
            a, b = self.coeff_a_n[i], self.coeff_b_n[i]
            if b < 0.0 or b + 2 * a < 0.0:
                self._fail("coeff_b_n", f"motor {i + 1}: the curve must increase on the range (b >= 0, b + 2a >= 0)")


class ThrustMap:
    def __init__(self, params: ThrustMapParams):
        self.params = params

    def thrust(self, i: int, pulse_us: float) -> float:
        """f_i(u) [N]."""
        p = self.params
        u_db = p.deadband_us[i]
        if pulse_us <= u_db:
            return 0.0
        x = (min(pulse_us, p.pwm_max_us) - u_db) / (p.pwm_max_us - u_db)
        return p.coeff_c_n[i] + p.coeff_b_n[i] * x + p.coeff_a_n[i] * x * x

    def voltage_factor(self, voltage_v: float | None) -> float:
        """(V/V_ref)^k, the thrust at a pulse relative to the curve; 1 while V is unknown."""
        p = self.params
        if voltage_v is None or not math.isfinite(voltage_v):
            return 1.0
        v = min(p.voltage_max_v, max(p.voltage_min_v, voltage_v))
        return (v / p.voltage_ref_v) ** p.voltage_exponent

    def max_thrust(self, i: int) -> float:
        return self.thrust(i, self.params.pwm_max_us)

    def pulse_for(self, i: int, thrust_n: float) -> float:
        """Armed: the pulse that gives ``thrust_n``, within [pwm_idle_us, pwm_max_us]."""
        p = self.params
        a, b, c = p.coeff_a_n[i], p.coeff_b_n[i], p.coeff_c_n[i]
        u_db = p.deadband_us[i]
        if thrust_n <= c:
            x = 0.0
        elif thrust_n >= self.max_thrust(i):
            x = 1.0
        elif abs(a) < 1e-12:
            x = (thrust_n - c) / b
        else:
            x = (-b + math.sqrt(b * b + 4 * a * (thrust_n - c))) / (2 * a)
        u = u_db + x * (p.pwm_max_us - u_db)
        return min(p.pwm_max_us, max(p.pwm_idle_us, u))
