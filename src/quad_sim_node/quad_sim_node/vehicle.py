"""Physical parameters of the simulated vehicle, in the plant's own frames (world ENU, body FLU)."""
from __future__ import annotations


from dataclasses import dataclass

import numpy as np

from quad_common.config import Validated, param


@dataclass(frozen=True)
class VehicleParams(Validated):
    """Rigid-body parameters. The inertia is about the centre of mass, expressed in body FLU."""

    mass_kg: float = param("vehicle mass", "kg", lo=0.0, lo_open=True, hi=100.0)
    inertia_flu_kgm2: tuple[float, ...] = param(
        "inertia tensor about the centre of mass in body FLU, 9 values row-major "
        "(products of inertia included)", "kg·m²", lo=-100.0, hi=100.0)
    gravity_mps2: float = param("gravitational acceleration", "m/s²", lo=0.0, hi=1000.0)

    def _validate(self) -> None:
        j = self.inertia_flu_kgm2
        if len(j) != 9:
            self._fail("inertia_flu_kgm2", f"must have 9 values (3x3 row-major), has {len(j)}")
        m = np.array(j, dtype=float).reshape(3, 3)
        scale = float(np.max(np.abs(m)))
        if not np.allclose(m, m.T, rtol=0.0, atol=1e-12 * max(scale, 1e-30)):
            self._fail("inertia_flu_kgm2", "must be symmetric")
        eig = np.linalg.eigvalsh(m)
        if eig[0] <= 0.0:
            self._fail("inertia_flu_kgm2", f"must be positive definite (principal moments {eig.tolist()})")
        # A rigid body's principal moments satisfy J_a + J_b >= J_c for every permutation (the mass
        # distribution's second moments are non-negative); a tensor that violates it is no body.
        tol = 1e-9 * float(eig[2])
        if eig[0] + eig[1] < eig[2] - tol:
            self._fail("inertia_flu_kgm2",
                       f"principal moments {eig.tolist()} violate the triangle inequality "
                       f"J1 + J2 >= J3 ({eig[0] + eig[1]:.6g} < {eig[2]:.6g})")

    @property
    def inertia(self) -> np.ndarray:
        return np.array(self.inertia_flu_kgm2, dtype=float).reshape(3, 3)

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_mps2


def inertia_flu_from_frd(j_frd: np.ndarray) -> np.ndarray:
    """J in FLU from J in FRD: J' = C J C with C = diag(1, -1, -1) (flips the xy and xz products)."""
    c = np.diag([1.0, -1.0, -1.0])
    return c @ np.asarray(j_frd, dtype=float) @ c




@dataclass(frozen=True)
class PlantParams(Validated):
    """The rigid body and its integration step (the part of the ``quad_sim`` section the paper needs)."""

    vehicle: VehicleParams
    plant_dt_s: float = param("fixed RK4 step of the plant", "s", lo=1e-6, hi=0.02)
