"""`quadfly motor-test`: spin one motor at a time, props off, through the real link and stage. No ROS.

What a lab does before the first hover: check that motor i of the bridge's mixer table is the motor
at that position and that it turns the way its yaw sign says. The bridge core sends the frames (the
same signing, ids and ARM/ACK as in flight), so the stage, its failsafe and its checks all take part.

1. wait for the stage's HEARTBEAT; refuse if it reports armed (something else is flying it);
2. an explicit confirmation (props off), unless ``confirm`` is given;
3. ARM (acknowledged), then for each motor: ``pulse_us`` on that motor and the minimum on the others,
   streamed at ``frame_rate_hz`` for ``duration_s``, then the minimum for ``pause_s``; the stage's
   SERVO_OUTPUT_RAW tells which outputs really carried the pulse;
4. minimum pulses and DISARM, whatever happened (Ctrl-C included).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from quad_common.config import ConfigError, Validated, param

NAMES = ("front-right", "back-left", "front-left", "back-right")


@dataclass(frozen=True)
class MotorTestParams(Validated):
    max_pulse_us: float = param("the highest pulse motor-test sends (props off, but a motor still must not "
                                "run away)", "µs", lo=1000.0, hi=1600.0)
    max_duration_s: float = param("the longest time one motor may spin", "s", lo=0.1, hi=30.0)
    frame_rate_hz: float = param("pulse frames per second while a motor spins", "Hz", lo=10.0, hi=200.0)
    pause_s: float = param("minimum pulses between two motors", "s", lo=0.0, hi=10.0)
    heartbeat_timeout_s: float = param("how long to wait for the stage's heartbeat", "s", lo=0.5, hi=60.0)


class MotorTestError(RuntimeError):
    pass


def expected_rotation(yaw_sign: float) -> str:
    """Drag torque on the body +z (FLU, up) comes from a rotor turning clockwise seen from above."""
    return "clockwise seen from above" if yaw_sign > 0 else "counter-clockwise seen from above"


def motor_table(mixer) -> list[str]:
    xy = mixer.positions_flu_m
    return [f"motor {i + 1} ({NAMES[i] if mixer.frame == 'x' else 'see the mixer table'}): at x {xy[2 * i]:+.3f} m, "
            f"y {xy[2 * i + 1]:+.3f} m (FLU), should turn {expected_rotation(mixer.yaw_signs[i])}"
            for i in range(4)]


def run(bridge, p: MotorTestParams, motors, pulse_us: float, duration_s: float, confirm, log=print,
        clock=time.monotonic, sleep=time.sleep) -> dict:
    """Drive ``bridge`` (a quad_bridge.bridge.Bridge on an open link). ``confirm()`` returns True to go on."""
    tm = bridge.params.thrust_map
    if not tm.pwm_min_us < pulse_us <= p.max_pulse_us:
        raise ConfigError(f"--pulse {pulse_us:g}: must lie in ({tm.pwm_min_us:g}, max_pulse_us = {p.max_pulse_us:g}] µs")
    if not 0.0 < duration_s <= p.max_duration_s:
        raise ConfigError(f"--seconds {duration_s:g}: must lie in (0, max_duration_s = {p.max_duration_s:g}] s")
    bad = [m for m in motors if m not in (1, 2, 3, 4)]
    if bad or not motors:
        raise ConfigError(f"--motor {bad or motors}: motors are 1-4")

    def pump(until_s):
        while True:
            now = clock()
            bridge.tick(now)
            if now >= until_s:
                return
            sleep(min(0.005, max(0.0, until_s - now)))

    end = clock() + p.heartbeat_timeout_s
    while bridge.stage_armed is None:
        if clock() > end:
            raise MotorTestError(f"no heartbeat from the stage within {p.heartbeat_timeout_s:g} s: is it powered, "
                                 "and are the link and the key those of the bridge file?")
        pump(clock() + 0.02)
    if bridge.stage_armed:
        raise MotorTestError(f"the stage reports armed (state {bridge.stage_state}): motor-test runs only on a "
                             "disarmed vehicle")
    for line in motor_table(bridge.params.mixer):
        log(line)
    if not confirm():
        raise MotorTestError("not confirmed: nothing was sent")
    report = {"pulse_us": pulse_us, "duration_s": duration_s, "motors": {}}
    minimum = (tm.pwm_min_us,) * 4
    try:
        bridge.on_flight_state("ARMED", clock())
        end = clock() + bridge.params.ack_timeout_s * bridge.params.ack_retries + 0.5
        while bridge.awaiting_ack:
            if clock() > end or bridge.counters.ack_failures:
                raise MotorTestError("the stage did not acknowledge ARM")
            pump(clock() + 0.01)
        period = 1.0 / p.frame_rate_hz
        for m in motors:
            pulses = tuple(pulse_us if i == m - 1 else tm.pwm_min_us for i in range(4))
            log(f"motor {m}: {pulse_us:g} µs for {duration_s:g} s")
            seen = set()
            t_end = clock() + duration_s
            while clock() < t_end:
                bridge.send_pulses(pulses, clock())
                pump(clock() + period)
                if bridge.stage_outputs_us is not None:
                    seen.add(tuple(bridge.stage_outputs_us))
                if bridge.stage_state in ("FAILSAFE", "KILLED"):
                    raise MotorTestError(f"the stage went {bridge.stage_state} during motor {m}")
            bridge.send_pulses(minimum, clock())
            pump(clock() + p.pause_s)
            report["motors"][m] = {"stage_outputs_us": sorted(seen),
                                   "confirmed": tuple(int(round(u)) for u in pulses) in seen}
    finally:
        bridge.on_flight_state("DISARMED", clock())
        end = clock() + bridge.params.ack_timeout_s * bridge.params.ack_retries + 0.5
        while bridge.awaiting_ack and clock() < end:
            pump(clock() + 0.01)
    report["disarmed"] = not bridge.awaiting_ack
    return report
