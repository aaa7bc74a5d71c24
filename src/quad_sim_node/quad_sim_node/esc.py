"""The simulated vehicle's ESCs and rotors: pulse width -> thrust, the *true* curve of this vehicle.

Physics of the simulator, written separately from the bridge's calibration (quad_bridge/thrust_map.py)
and from the stage firmware (which knows pulses only): on a real vehicle the three differ too.

    x = (u - u_db) / (u_max - u_db),   f(u) = c + b x + a x²  for u > max(u_db, pwm_min), else 0

A pulse of 0 (no signal: the stage rebooting, its pins quiet) gives no thrust, as an ESC that has
lost its signal stops its motor.
"""
from __future__ import annotations

from dataclasses import dataclass

from quad_common.config import Validated, param


@dataclass(frozen=True)
class EscCurveParams(Validated):
    """The vehicle's real pulse -> thrust curve, per motor."""

    pwm_min_us: float = param("pulse at or below which the motors stop", "µs", lo=500.0, hi=2500.0)
    pwm_max_us: float = param("pulse of full thrust", "µs", lo=500.0, hi=2500.0)
    deadband_us: tuple[float, ...] = param("per motor: pulse at which thrust starts", "µs", lo=500.0, hi=2500.0)
    coeff_a_n: tuple[float, ...] = param("per motor: a", "N", lo=-50.0, hi=50.0)
    coeff_b_n: tuple[float, ...] = param("per motor: b", "N", lo=-50.0, hi=50.0)
    coeff_c_n: tuple[float, ...] = param("per motor: c", "N", lo=0.0, hi=50.0)

    def _validate(self) -> None:
        if self.pwm_min_us >= self.pwm_max_us:
            self._fail("pwm_min_us", "must be below pwm_max_us")
        for n in ("deadband_us", "coeff_a_n", "coeff_b_n", "coeff_c_n"):
            if len(getattr(self, n)) != 4:
                self._fail(n, "must have 4 values")

    def thrust(self, i: int, pulse_us: float) -> float:
        """Thrust of motor i [N] at ``pulse_us``."""
        u_db = self.deadband_us[i]
        if pulse_us <= max(u_db, self.pwm_min_us):
            return 0.0
        x = (min(pulse_us, self.pwm_max_us) - u_db) / (self.pwm_max_us - u_db)
        return self.coeff_c_n[i] + self.coeff_b_n[i] * x + self.coeff_a_n[i] * x * x
