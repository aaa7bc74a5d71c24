"""The controller's parameter set: the gains of eqs. 11-20, 38, 44 and the two model terms of eq. 44.

No defaults: every number comes from a params file in ``config/`` (see quad_common.config).
"""
from __future__ import annotations

from dataclasses import dataclass

from quad_common.config import Validated, param

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class SosmGains(Validated):
    """Gains of the paper's controller. Frames: body A (FRD) for attitude, world I (z down) for position."""

    kd_diag: Vec3 = param("K_d of eq. 20, diagonal (positive definite)", "N·m·s/rad", lo=0.0, lo_open=True, hi=1000.0)
    gamma_diag: Vec3 = param("γ of eq. 11, diagonal (positive definite): weight of the integral of sgn(S_q)",
                             "rad/s²", lo=0.0, lo_open=True, hi=10000.0)
    alpha: float = param("α of eqs. 11, 14: attitude-error feedback", "1/s", lo=0.0, lo_open=True, hi=1000000.0)
    k_sd: float = param("k of eq. 15: decay rate of S_d after t0 (not given in the paper)", "1/s",
                        lo=0.0, lo_open=True, hi=1000000.0)
    sigma_max: float = param("bound on |σ| per axis (eq. 12 integrates a sign without bound)", "s",
                             lo=0.0, lo_open=True, hi=1.0e7)
    k1: float = param("k1 of eq. 38: roll torque per y velocity", "N·m·s/m", lo=0.0, lo_open=True, hi=1000.0)
    k2: float = param("k2 of eq. 38: roll torque per y error", "N·m/m", lo=0.0, lo_open=True, hi=1000.0)
    k1_bar: float = param("k̄1 of eq. 38: pitch torque per x velocity", "N·m·s/m", lo=0.0, lo_open=True, hi=1000.0)
    k2_bar: float = param("k̄2 of eq. 38: pitch torque per x error", "N·m/m", lo=0.0, lo_open=True, hi=1000.0)
    l1: float = param("l1 of eq. 44: altitude velocity gain (s² + l1 s + l2 Hurwitz)", "1/s",
                      lo=0.0, lo_open=True, hi=1000000.0)
    l2: float = param("l2 of eq. 44: altitude position gain (s² + l1 s + l2 Hurwitz)", "1/s²",
                      lo=0.0, lo_open=True, hi=1000000.0)
    mass_kg: float = param("m of eq. 44: the vehicle mass the controller assumes", "kg", lo=0.0, lo_open=True, hi=100.0)
    gravity_mps2: float = param("g of eq. 44", "m/s²", lo=0.0, lo_open=True, hi=1000.0)

    def _validate(self) -> None:
        # s² + l1 s + l2 is Hurwitz iff l1 > 0 and l2 > 0 (Routh for degree 2); the field ranges
        # already enforce it, this states the reason where a reader looks for it.
        if not (self.l1 > 0.0 and self.l2 > 0.0):
            self._fail("l1", "s² + l1 s + l2 must be Hurwitz (l1 > 0 and l2 > 0)")
