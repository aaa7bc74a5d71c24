"""The bridge core: the controller's body wrench and flight state in, MAVLink frames toward the
onboard PWM stage out. No ROS imports; the node calls ``on_command``, ``on_flight_state``, ``tick``.

Rules (docs/design.md, "Bridge and link"):
* one frame per command, the newest only, sent at once; never a queue, never a resend;
* a command older than ``command_timeout_s`` is never sent (nor extrapolated): the stage's own
  link-loss failsafe takes over. Its stamp is the pose's, so maybe the mocap PC's clock: judged as the
  controller judges motion capture (quad_common/stamp_offset.py): a stamp further than
  ``max_stamp_offset_s`` from the local clock (less the estimated constant offset, with
  ``estimate_stamp_offset``) is refused as ``stamp_offset``; stamps must increase within the stream
  (``out_of_order``); the age is the local clock minus the stamp brought onto it (with the estimate:
  the latency above the usual one). No single command can lock the stream out: when commands arrive
  but none was in order for ``command_timeout_s`` of receive time, the order is re-anchored on the
  next one;
* DISARMED or EMERGENCY from the controller: minimum pulses at once, then a DISARM command;
  ARMED: an ARM command. Both as COMMAND_LONG, retried until COMMAND_ACK;
* HEARTBEAT at ``heartbeat_period_s``; the vehicle's heartbeats give its age, armed flag and state;
* only frames from the vehicle (``link.target_system``/``target_component``) are taken; a COMMAND_ACK
  must be addressed to this side; others are counted as ``wrong_source`` / ``wrong_target``;
* the vehicle's SYS_STATUS gives ``battery_voltage_v`` [V] (None until received), which scales the
  thrust map (``ThrustMap.voltage_factor``: thrust ∝ (V/V_ref)^k at equal pulse).
* ``kill()`` (the node's ``~/kill``, independent of the controller): minimum pulses at once and a
  DISARM, latched: no command is forwarded again until the controller's flight state has gone
  DISARMED and then armed again;
* TIMESYNC every ``timesync_period_s``: the link's round trip (link_latency.RttMeter); ``link_latency_s``
  (RTT median / 2, None until answered) goes into ``vehicle_state`` and /diagnostics;
* ``vehicle_state()``: what the controller's interlocks need to know of the vehicle (its keys are
  ``quad_sosm_control.safety.VEHICLE_STATE_KEYS``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quad_common.config import Validated, param
from quad_common.stamp_offset import StampOffset

from .link_latency import RttMeter
from .mavlink_link import Endpoint, mavlink
from .mixer import Mixer, MixerParams
from .thrust_map import ThrustMap, ThrustMapParams

Vec3 = tuple[float, float, float]
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARMED_STATES = ("ARMED", "TAKING_OFF", "FLYING", "LANDING")
# The stage's HEARTBEAT custom_mode: index into its states (firmware/pwm_stage/stage_core.py STATES).
STAGE_STATES = ("DISARMED", "ARMED", "ACTIVE", "RAMP", "FAILSAFE", "KILLED")
UINT16_UNKNOWN = 65535


@dataclass(frozen=True)
class LinkParams(Validated):
    transport: str = param("udp or serial", choices=("udp", "serial"))
    udp_local: str = param("udp: local address host:port to bind")
    udp_remote: str = param("udp: the vehicle's address host:port (empty: reply to the last sender)")
    serial_device: str = param("serial: device, e.g. /dev/ttyUSB0 (XBee) or a pty")
    baud: int = param("serial: baud rate (8N1)", "bit/s", lo=1200, hi=4000000)
    capacity_bytes_per_s: float = param("link capacity for the utilisation figure (serial: baud/10 is used "
                                        "if larger; an XBee ZB really gives ~4400 B/s)", "B/s", lo=1.0, hi=1000000000.0)
    key_file: str = param("file with the 32-byte MAVLink 2 signing key (mode 600); empty: no signing")
    require_signed: bool = param("reject incoming frames that are not signed with the key")
    link_id: int = param("MAVLink 2 signing link id of this side", "", lo=0, hi=255)
    system_id: int = param("MAVLink system id of this side", "", lo=1, hi=255)
    component_id: int = param("MAVLink component id of this side", "", lo=0, hi=255)
    target_system: int = param("system id of the other side", "", lo=0, hi=255)
    target_component: int = param("component id of the other side", "", lo=0, hi=255)


@dataclass(frozen=True)
class BridgeParams(Validated):
    mixer: MixerParams
    thrust_map: ThrustMapParams
    link: LinkParams
    encoding: str = param("'pwm': four pulse widths (RC_CHANNELS_OVERRIDE channels 1-4); 'actuator_controls': "
                          "SET_ACTUATOR_CONTROL_TARGET group 0, for a stage that mixes onboard",
                          choices=("pwm", "actuator_controls"))
    command_timeout_s: float = param("a command older than this is never sent; with none sent for this long (receive "
                                     "time) the stamp order is re-anchored", "s", lo=0.0, lo_open=True, hi=1.0)
    max_stamp_offset_s: float = param("refuse a command whose stamp differs from the local clock at its arrival (less "
                                      "the estimated offset) by more than this", "s", lo=0.0, lo_open=True, hi=3600.0)
    estimate_stamp_offset: bool = param("estimate a constant offset between the stamps (the poses', maybe the mocap "
                                        "PC's clock) and the local clock and remove it")
    stamp_offset_window: int = param("the offset estimate is the median of the last this many commands' stamp - "
                                     "clock", "", lo=1, hi=1000)
    heartbeat_period_s: float = param("HEARTBEAT period", "s", lo=0.1, hi=10.0)
    ack_timeout_s: float = param("resend ARM/DISARM when not acknowledged within this", "s", lo=0.01, hi=5.0)
    ack_retries: int = param("how many times ARM/DISARM is sent at most", "", lo=1, hi=100)
    vehicle_state_period_s: float = param("vehicle_state is published at this period and on every change", "s",
                                          lo=0.01, hi=1.0)
    timesync_period_s: float = param("a TIMESYNC request (the link's round trip) every this; 60 B a frame", "s",
                                     lo=0.1, hi=60.0)
    timesync_timeout_s: float = param("a TIMESYNC not answered within this is lost", "s", lo=0.01, hi=10.0)
    timesync_window: int = param("RTT and loss are over the last this many TIMESYNC requests", "", lo=1, hi=100000)
    actuator_torque_max_nm: Vec3 = param("actuator_controls: torque (FRD) that maps to ±1", "N·m",
                                         lo=0.0, lo_open=True, hi=100.0)
    actuator_thrust_max_n: float = param("actuator_controls: collective thrust that maps to 1", "N",
                                         lo=0.0, lo_open=True, hi=1000.0)


@dataclass
class BridgeCounters:
    commands: int = 0
    sent: int = 0
    stale_dropped: int = 0
    stamp_offset_dropped: int = 0
    out_of_order_dropped: int = 0
    reanchored: int = 0
    busy_dropped: int = 0
    non_finite: int = 0
    saturated: int = 0
    acks: int = 0
    ack_failures: int = 0
    kills: int = 0
    killed_dropped: int = 0


class Bridge:
    def __init__(self, params: BridgeParams, endpoint: Endpoint):
        self.params = params
        self.ep = endpoint
        self.mixer = Mixer(params.mixer)
        self.map = ThrustMap(params.thrust_map)
        self.counters = BridgeCounters()
        self.flight_state = "DISARMED"
        self.armed = False                      # what we have asked the stage for
        self.stage_armed: bool | None = None    # what its heartbeat (or its ARM/DISARM acknowledgement) says
        self.stage_state: str | None = None     # its failsafe state, from the heartbeat's custom_mode
        self.battery_voltage_v: float | None = None   # from its SYS_STATUS
        self.stage_errors: dict[str, int] = {}  # its SYS_STATUS error counters
        self.stage_outputs_us: tuple[int, ...] | None = None   # its SERVO_OUTPUT_RAW: what the ESCs get
        self.stage_system_status: int | None = None   # MAV_STATE of its heartbeat
        self.killed = False                     # the kill latch
        self._killed_disarmed_seen = False      # since the kill, the controller has been DISARMED
        self.last_pulses_us: tuple[float, ...] = (params.thrust_map.pwm_min_us,) * 4
        self._pending_cmd: tuple[int, float, int, float] | None = None   # (arm, t_sent, tries, t_first)
        self._next_heartbeat = -math.inf
        self.messages_in: dict[str, int] = {}
        self.stamps = StampOffset(params.max_stamp_offset_s, params.estimate_stamp_offset, params.stamp_offset_window)
        self._last_stamp: float | None = None     # stamp of the newest command that passed the stamp rules
        self._last_rx: float | None = None        # its receive time
        self.rtt = RttMeter(params.timesync_timeout_s, params.timesync_window)
        self.link_latency_s: float | None = None    # one-way estimate [s]: RTT median / 2
        self._next_timesync = -math.inf

    # --- outgoing ---------------------------------------------------------------------------------
    def min_pulses(self) -> tuple[float, ...]:
        return (self.params.thrust_map.pwm_min_us,) * 4

    def _send_pulses(self, pulses, now_s: float, drop_if_busy: bool = True) -> bool:
        """Commands are dropped when the link is busy (newest only); minimum pulses never are."""
        p = self.params.link
        ch = [int(round(u)) for u in pulses]
        msg = mavlink.MAVLink_rc_channels_override_message(p.target_system, p.target_component,
                                                           ch[0], ch[1], ch[2], ch[3], 0, 0, 0, 0)
        ok = self.ep.send(msg, now_s, drop_if_busy=drop_if_busy)
        if ok:
            self.last_pulses_us = tuple(float(c) for c in ch)
        return ok

    def _send_controls(self, thrust_n: float, torque_flu: Vec3, now_s: float) -> bool:
        p = self.params
        tm = p.actuator_torque_max_nm
        # PX4's group 0 convention: roll, pitch, yaw in FRD, normalised; throttle in [0, 1].
        frd = (torque_flu[0], -torque_flu[1], -torque_flu[2])
        ctl = [max(-1.0, min(1.0, v / m)) for v, m in zip(frd, tm)]
        ctl.append(max(0.0, min(1.0, thrust_n / p.actuator_thrust_max_n)))
        msg = mavlink.MAVLink_set_actuator_control_target_message(int(now_s * 1e6), 0, p.link.target_system,
                                                                  p.link.target_component, ctl + [0.0] * 4)
        return self.ep.send(msg, now_s, drop_if_busy=True)

    def send_pulses(self, pulses_us, now_s: float) -> bool:
        """Raw pulses (`quadfly motor-test`), only while the stage has been asked to arm, each within
        [pwm_min_us, pwm_max_us]; never from a flight (the controller's commands go through on_command)."""
        tm = self.params.thrust_map
        if not self.armed:
            raise RuntimeError("pulses are sent only after an ARM")
        if len(pulses_us) != 4 or not all(tm.pwm_min_us <= u <= tm.pwm_max_us for u in pulses_us):
            raise ValueError(f"pulses {list(pulses_us)}: four values in [{tm.pwm_min_us}, {tm.pwm_max_us}] µs")
        return self._send_pulses(pulses_us, now_s)

    def on_command(self, thrust_n: float, torque_flu: Vec3, stamp_s: float, now_s: float,
                   rx_s: float | None = None) -> bool:
        """A new command_wrench stamped ``stamp_s``, received at ``now_s`` (the local ROS clock, the one
        the stamps are compared with) and ``rx_s`` (a monotonic receive clock; default now_s): mixed,
        mapped, sent now, or dropped (non-finite, stamp_offset, out_of_order, stale, disarmed, busy)."""
        c = self.counters
        c.commands += 1
        if not all(math.isfinite(v) for v in (thrust_n, *torque_flu, stamp_s)):
            c.non_finite += 1
            return False
        if self.killed:
            c.killed_dropped += 1
            return False
        if not self.stamps.check(stamp_s, now_s):
            c.stamp_offset_dropped += 1
            return False
        rx = now_s if rx_s is None else rx_s
        timeout = self.params.command_timeout_s
        if self._last_stamp is not None and stamp_s <= self._last_stamp:
            if rx - self._last_rx <= timeout:
                c.out_of_order_dropped += 1
                return False
            c.reanchored += 1          # commands arrive, none passed for command_timeout_s: start afresh
        self._last_stamp, self._last_rx = stamp_s, rx
        if now_s - self.stamps.local_s(stamp_s) > timeout:
            c.stale_dropped += 1
            return False
        if self.flight_state in ("DISARMED", "EMERGENCY") or not self.armed:
            return False
        if self.params.encoding == "pwm":
            mix = self.mixer.mix(thrust_n, torque_flu)
            c.saturated += mix.saturated
            k = self.map.voltage_factor(self.battery_voltage_v)
            pulses = [self.map.pulse_for(i, f / k) for i, f in enumerate(mix.thrust_n)]
            ok = self._send_pulses(pulses, now_s)
        else:
            ok = self._send_controls(thrust_n, torque_flu, now_s)
        if ok:
            c.sent += 1
        else:
            c.busy_dropped += 1
        return ok

    def on_flight_state(self, state: str, now_s: float) -> None:
        old = self.flight_state
        self.flight_state = state
        if state in ("DISARMED", "EMERGENCY"):
            self._send_pulses(self.min_pulses(), now_s, drop_if_busy=False)     # at once, before anything else
            self._killed_disarmed_seen = self._killed_disarmed_seen or state == "DISARMED"
            if self.armed or old != state:
                self.armed = False
                self._command_arm(False, now_s)
        elif self.killed and not self._killed_disarmed_seen:
            return          # the flight that was killed: it stays killed until the controller has disarmed
        elif state in ARMED_STATES and not self.armed:
            self.killed = False                                 # disarmed since the kill, armed again: released
            # The latched state may skip ARMED (DISARMED -> TAKING_OFF): any armed state arms.
            self.armed = True
            self._command_arm(True, now_s)

    def kill(self, now_s: float) -> None:
        """Minimum pulses now (never dropped for a busy link), then DISARM (retried until acknowledged,
        with minimum pulses before each retry); latched (see the module docstring)."""
        self.counters.kills += 1
        self.killed = True
        self._killed_disarmed_seen = self.flight_state == "DISARMED"
        self._send_pulses(self.min_pulses(), now_s, drop_if_busy=False)
        self.armed = False
        self._command_arm(False, now_s)

    def vehicle_state(self, now_s: float) -> dict:
        """The bridge's view of the vehicle, as published on ``vehicle_state`` (JSON)."""
        hb = self.heartbeat_age_s(now_s)
        status = self.stage_system_status
        name = self.stage_state           # the firmware's own state (HEARTBEAT custom_mode) when it says one
        if name is None and status is not None:
            e = mavlink.enums["MAV_STATE"].get(status)
            name = e.name.removeprefix("MAV_STATE_") if e is not None else str(status)
        return {"stamp_s": now_s, "heartbeat_age_s": hb if math.isfinite(hb) else None,
                "stage_armed": self.stage_armed, "stage_state": name, "arm_ack_pending": self.awaiting_ack,
                "battery_v": getattr(self, "battery_voltage_v", None),
                "link_latency_s": self.link_latency_s, "killed": self.killed}

    def _command_arm(self, arm: bool, now_s: float) -> None:
        self._pending_cmd = (int(arm), -math.inf, 0, now_s)
        self._retry(now_s)

    def _retry(self, now_s: float) -> None:
        if self._pending_cmd is None:
            return
        arm, t_sent, tries, t0 = self._pending_cmd
        p, lp = self.params, self.params.link
        if now_s - t_sent < p.ack_timeout_s:
            return
        if tries >= p.ack_retries:
            self.counters.ack_failures += 1
            self._pending_cmd = None
            return
        if not arm and tries:       # a DISARM not yet acknowledged: the pulses may not have arrived either
            self._send_pulses(self.min_pulses(), now_s, drop_if_busy=False)
        msg = mavlink.MAVLink_command_long_message(lp.target_system, lp.target_component,
                                                   MAV_CMD_COMPONENT_ARM_DISARM, tries, float(arm), 0, 0, 0, 0, 0, 0)
        self.ep.send(msg, now_s)
        self._pending_cmd = (arm, now_s, tries + 1, t0)

    @property
    def awaiting_ack(self) -> bool:
        return self._pending_cmd is not None

    # --- periodic -----------------------------------------------------------------------------------
    def tick(self, now_s: float) -> None:
        lp = self.params.link
        for m in self.ep.receive():
            t = m.get_type()
            if (m.get_srcSystem(), m.get_srcComponent()) != (lp.target_system, lp.target_component):
                self.ep.stats.reject("wrong_source")
                continue
            self.messages_in[t] = self.messages_in.get(t, 0) + 1
            if t == "HEARTBEAT":
                self.ep.stats.last_heartbeat_s = now_s
                self.stage_armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.stage_state = STAGE_STATES[m.custom_mode] if m.custom_mode < len(STAGE_STATES) else None
                self.stage_system_status = m.system_status
            elif t == "SERVO_OUTPUT_RAW":
                self.stage_outputs_us = (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)
            elif t == "SYS_STATUS":
                self.battery_voltage_v = None if m.voltage_battery == UINT16_UNKNOWN else m.voltage_battery / 1000.0
                self.stage_errors = {"comm": m.errors_comm, "target_or_source": m.errors_count1,
                                     "signing": m.errors_count2, "framing": m.errors_count3,
                                     "content": m.errors_count4, "drop_rate_pct": m.drop_rate_comm / 100.0}
            elif t == "COMMAND_ACK" and m.command == MAV_CMD_COMPONENT_ARM_DISARM and self._pending_cmd:
                if m.target_system not in (0, lp.system_id) or m.target_component not in (0, lp.component_id):
                    self.ep.stats.reject("wrong_target")
                elif m.result == mavlink.MAV_RESULT_ACCEPTED:
                    self.counters.acks += 1
                    self.stage_armed = bool(self._pending_cmd[0])   # the stage did it (its heartbeat follows)
                    self._pending_cmd = None
            elif t == "TIMESYNC" and m.tc1 != 0:       # an answer (pymavlink's TIMESYNC has no target fields)
                if self.rtt.answer(m.ts1, now_s) is not None:
                    self.link_latency_s = self.rtt.stats().one_way_s
        self._retry(now_s)
        self._timesync(now_s)
        if now_s >= self._next_heartbeat:
            self._next_heartbeat = now_s + self.params.heartbeat_period_s
            hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                   mavlink.MAV_STATE_ACTIVE, 3)
            self.ep.send(hb, now_s)

    def _timesync(self, now_s: float) -> None:
        if now_s < self._next_timesync:
            return
        self._next_timesync = now_s + self.params.timesync_period_s
        lost = self.rtt.stats().lost
        ts1 = self.rtt.request(now_s)
        if self.rtt.stats().lost != lost:
            self.link_latency_s = self.rtt.stats().one_way_s
        self.ep.send(mavlink.MAVLink_timesync_message(0, ts1), now_s)

    def heartbeat_age_s(self, now_s: float) -> float:
        return now_s - self.ep.stats.last_heartbeat_s
