"""Emulated onboard PWM stage: what runs on the vehicle between the radio and the four ESCs.

MAVLink in (through ``quad_bridge.mavlink_link``: the link layer a firmware would share), with
every frame's signature verified before its stream timestamp advances; unsigned, replayed and
forged frames rejected and counted. Decodes

* RC_CHANNELS_OVERRIDE channels 1-4: pulse widths [µs] for motors 1-4;
* SET_ACTUATOR_CONTROL_TARGET group 0: normalised roll, pitch, yaw (FRD) and throttle, mixed
  onboard with the vehicle's own geometry;
* COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM, answered with COMMAND_ACK.

Pulses become thrust through the vehicle's *true* ESC/rotor curve (its own params, which may
differ from the bridge's calibration, as in reality). Own link-loss failsafe, on the age of the
last pulse frame: up to ``hold_s`` keep the last pulses; then ramp each motor's thrust linearly to
zero by ``ramp_end_s``; then minimum pulses and a latched disarm. Re-arming needs an ARM command,
and the motors start again only on a pulse frame received after it (a fresh stream).
Sends HEARTBEAT (armed flag, state) and SERVO_OUTPUT_RAW (the pulses it outputs) back.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quad_common.config import Validated, param

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class EscCurveParams(Validated):
    """The vehicle's real pulse -> thrust curve: f = c + b x + a x², x = (u - u_db)/(u_max - u_db)."""

    pwm_min_us: float = param("pulse at or below which the motors stop", "µs", lo=500.0, hi=2500.0)
    pwm_max_us: float = param("pulse of full thrust", "µs", lo=500.0, hi=2500.0)
    deadband_us: tuple[float, ...] = param("per motor: pulse at which thrust starts", "µs", lo=0.0, hi=3000.0)
    coeff_a_n: tuple[float, ...] = param("per motor: a", "N", lo=-100.0, hi=100.0)
    coeff_b_n: tuple[float, ...] = param("per motor: b", "N", lo=-100.0, hi=100.0)
    coeff_c_n: tuple[float, ...] = param("per motor: c", "N", lo=0.0, hi=1000.0)

    def _validate(self) -> None:
        if self.pwm_min_us >= self.pwm_max_us:
            self._fail("pwm_min_us", "must be below pwm_max_us")
        for n in ("deadband_us", "coeff_a_n", "coeff_b_n", "coeff_c_n"):
            if len(getattr(self, n)) != 4:
                self._fail(n, "must have 4 values")

    def thrust(self, i: int, pulse_us: float) -> float:
        u_db = self.deadband_us[i]
        if pulse_us <= max(u_db, self.pwm_min_us):
            return 0.0
        x = (min(pulse_us, self.pwm_max_us) - u_db) / (self.pwm_max_us - u_db)
        return self.coeff_c_n[i] + self.coeff_b_n[i] * x + self.coeff_a_n[i] * x * x


@dataclass(frozen=True)
class StageParams(Validated):
    curve: EscCurveParams
    hold_s: float = param("link loss: keep the last pulses this long", "s", lo=0.0, hi=5.0)
    ramp_end_s: float = param("link loss: thrust ramps to zero by this age, then disarm (latched)", "s",
                              lo=0.0, lo_open=True, hi=10.0)
    heartbeat_period_s: float = param("HEARTBEAT period", "s", lo=0.1, hi=10.0)
    telemetry_period_s: float = param("SERVO_OUTPUT_RAW period", "s", lo=0.01, hi=10.0)
    actuator_torque_max_nm: Vec3 = param("actuator_controls: torque (FRD) of ±1", "N·m", lo=0.0, lo_open=True, hi=100.0)
    actuator_thrust_max_n: float = param("actuator_controls: collective thrust of 1", "N", lo=0.0, lo_open=True, hi=1000.0)

    def _validate(self) -> None:
        if self.ramp_end_s <= self.hold_s:
            self._fail("ramp_end_s", f"must be after hold_s = {self.hold_s}")


@dataclass
class StageCounters:
    pulse_frames: int = 0
    control_frames: int = 0
    bad_pulses: int = 0
    arm_commands: int = 0
    disarm_commands: int = 0
    failsafe_disarms: int = 0


class PwmStage:
    """``endpoint``: a quad_bridge.mavlink_link.Endpoint (require_signed on the vehicle side);
    ``mixer``: callable (thrust, torque_flu) -> 4 motor thrusts, the vehicle's onboard mixer."""

    def __init__(self, params: StageParams, endpoint, mixer, mavlink):
        self.params = params
        self.ep = endpoint
        self.mix = mixer
        self.mav = mavlink
        self.counters = StageCounters()
        self.armed = False
        self.latched_failsafe = False
        self._fresh_after_arm = False
        self.pulses_us = [params.curve.pwm_min_us] * 4
        self._last_thrust = [0.0] * 4
        self._direct_thrust: list[float] | None = None
        self.last_rx_s = -math.inf
        self._next_hb = -math.inf
        self._next_tel = -math.inf
        self.state = "DISARMED"          # DISARMED | ACTIVE | HOLD | RAMP | FAILSAFE

    def _ack(self, cmd: int, ok: bool, now_s: float) -> None:
        res = self.mav.MAV_RESULT_ACCEPTED if ok else self.mav.MAV_RESULT_DENIED
        self.ep.send(self.mav.MAVLink_command_ack_message(cmd, res), now_s)

    def _handle(self, m, now_s: float) -> None:
        t = m.get_type()
        p = self.params
        if t == "COMMAND_LONG" and m.command == 400:
            if m.param1 >= 0.5:
                self.counters.arm_commands += 1
                self.armed, self.latched_failsafe, self._fresh_after_arm = True, False, False
                self.state = "ARMED"
            else:
                self.counters.disarm_commands += 1
                self._disarm()
            self._ack(400, True, now_s)
        elif t == "RC_CHANNELS_OVERRIDE":
            ch = [m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw]
            if not all(p.curve.pwm_min_us - 1 <= c <= p.curve.pwm_max_us + 1 for c in ch):
                self.counters.bad_pulses += 1
                return
            self.counters.pulse_frames += 1
            self._accept_stream(now_s)
            if self.armed:
                self.pulses_us = [float(c) for c in ch]
                self._direct_thrust = None
        elif t == "SET_ACTUATOR_CONTROL_TARGET" and m.group_mlx == 0:
            c = list(m.controls[:4])
            if not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in c) or c[3] < 0.0:
                self.counters.bad_pulses += 1
                return
            self.counters.control_frames += 1
            self._accept_stream(now_s)
            if self.armed:
                tm = p.actuator_torque_max_nm
                torque_flu = (c[0] * tm[0], -c[1] * tm[1], -c[2] * tm[2])
                self._direct_thrust = list(self.mix(c[3] * p.actuator_thrust_max_n, torque_flu))

    def _accept_stream(self, now_s: float) -> None:
        self.last_rx_s = now_s
        if self.armed:
            self._fresh_after_arm = True

    def _disarm(self) -> None:
        self.armed = False
        self.pulses_us = [self.params.curve.pwm_min_us] * 4
        self._direct_thrust = None
        self.state = "DISARMED"

    def step(self, now_s: float) -> list[float]:
        """Handle what has arrived, apply the failsafe, and return the four motor thrusts [N]."""
        for m in self.ep.receive():
            self._handle(m, now_s)
        p = self.params
        age = now_s - self.last_rx_s
        if not self.armed or not self._fresh_after_arm:
            thrust = [0.0] * 4
            if self.armed:
                self.state = "ARMED"
        elif age <= p.hold_s:
            thrust = (list(self._direct_thrust) if self._direct_thrust is not None else
                      [p.curve.thrust(i, u) for i, u in enumerate(self.pulses_us)])
            self._last_thrust = thrust
            self.state = "ACTIVE" if age <= 0.05 else "HOLD"
        elif age <= p.ramp_end_s:
            k = (p.ramp_end_s - age) / (p.ramp_end_s - p.hold_s)
            thrust = [f * k for f in self._last_thrust]
            self.state = "RAMP"
        else:
            self.counters.failsafe_disarms += 1
            self._disarm()
            self.latched_failsafe = True
            self.state = "FAILSAFE"
            thrust = [0.0] * 4
        self._periodic(now_s)
        return thrust

    def _periodic(self, now_s: float) -> None:
        mav = self.mav
        if now_s >= self._next_hb:
            self._next_hb = now_s + self.params.heartbeat_period_s
            mode = mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            status = mav.MAV_STATE_CRITICAL if self.latched_failsafe else (
                mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY)
            self.ep.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_GENERIC, mode, 0,
                                                       status, 3), now_s)
        if now_s >= self._next_tel:
            self._next_tel = now_s + self.params.telemetry_period_s
            u = [int(round(x)) for x in self.pulses_us]
            self.ep.send(mav.MAVLink_servo_output_raw_message(int(now_s * 1e6) & 0xFFFFFFFF, 0, *u, 0, 0, 0, 0), now_s)
