"""One interface for every position/attitude controller of the suite (the paper's SOSM, the
tracking SOSM, and the baselines users would pick instead), so that one harness flies them all
(``quadfly bench control``). World ENU, body FLU, SI units.

``step(state, target, dt)`` is called once per motion-capture sample with the measured interval;
it returns the body wrench to hold until the next sample.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from .flatness import FlatPoint
from .quaternion import Quat, Vec3


@dataclass(frozen=True, slots=True)
class State:
    """What the controller measures (motion capture), world ENU / body FLU."""

    pos_enu: Vec3
    vel_enu: Vec3
    q_enu_flu: Quat
    omega_flu: Vec3


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """Attitude-only flight (the paper's loop): track q_d and Ω_d at a fixed collective thrust."""

    q_enu_flu: Quat
    omega_flu: Vec3
    thrust_n: float


@dataclass(frozen=True, slots=True)
class Target:
    point: FlatPoint                          # position reference with derivatives and yaw
    attitude: AttitudeTarget | None = None    # set: attitude-only flight, position ignored
    segment: int = 0                          # a change marks a new reference segment (eq. 15's t0)


@dataclass(frozen=True, slots=True)
class Wrench:
    thrust_n: float
    torque_flu: Vec3
    q_d_enu_flu: Quat | None = None           # the attitude the controller aimed at (for the figures)
    info: dict = field(default_factory=dict)  # internal signals worth plotting


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def step(self, state: State, target: Target, dt_s: float) -> Wrench: ...
