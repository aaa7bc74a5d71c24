"""External force and torque on the vehicle: steady wind plus an optional gust window."""
from __future__ import annotations

from dataclasses import dataclass

from quad_common.config import Validated, param

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class DisturbanceParams(Validated):
    """F(t) without gravity (world ENU) and d(t) (body FLU) of eqs. 1 and 3."""

    force_w_n: Vec3 = param("steady external force in world ENU (wind drag)", "N", lo=-1000.0, hi=1000.0)
    torque_b_nm: Vec3 = param("steady external torque in body FLU", "N·m", lo=-100.0, hi=100.0)
    gust_force_w_n: Vec3 = param("additional force during the gust window, world ENU", "N", lo=-1000.0, hi=1000.0)
    gust_start_s: float = param("gust window start (simulated time)", "s", lo=0.0, hi=3600.0)
    gust_duration_s: float = param("gust window length (0: no gust)", "s", lo=0.0, hi=3600.0)


class Disturbances:
    def __init__(self, params: DisturbanceParams):
        self.params = params

    def force_w(self, t_s: float) -> Vec3:
        p = self.params
        f = p.force_w_n
        if p.gust_duration_s > 0.0 and p.gust_start_s <= t_s < p.gust_start_s + p.gust_duration_s:
            g = p.gust_force_w_n
            return (f[0] + g[0], f[1] + g[1], f[2] + g[2])
        return f

    def torque_b(self, t_s: float) -> Vec3:
        return self.params.torque_b_nm
