"""The stage firmware driven by a script: a fake board, a scripted ticks clock, and a bridge-side
sender built on pymavlink (an independent encoder), so the tests are deterministic and fast."""
import dataclasses

from helpers import sim_params
from quad_bridge.mavlink_link import mavlink
from quad_sim_node import fake_machine
from quad_sim_node.pwm_stage import firmware_config, stage_board, stage_core, stage_pins

KEY = bytes(range(32))
OTHER_KEY = bytes([7]) * 32
TS0 = 400_000_000_000_000          # a signing timestamp [10 µs] in 2027


def stage_cfg(**over):
    p = sim_params()
    link = dataclasses.replace(p.stage_link, require_signed=True)
    cfg = firmware_config(p.stage, link)
    cfg.update(over)
    return cfg


class Gcs:
    """Frames as the bridge sends them (system 255, component 190, link 1), signed with ``key``."""

    def __init__(self, key=KEY, sysid=255, compid=190, link_id=1, ts=TS0):
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.key = key
        if key is not None:
            self.mav.signing.secret_key, self.mav.signing.link_id = key, link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = ts

    def pack(self, msg) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def pulses(self, ch, target=(1, 1)) -> bytes:
        return self.pack(mavlink.MAVLink_rc_channels_override_message(*target, *ch, 0, 0, 0, 0))

    def arm(self, on=True, target=(1, 1), confirmation=0) -> bytes:
        return self.pack(mavlink.MAVLink_command_long_message(*target, 400, confirmation, 1.0 if on else 0.0,
                                                              0, 0, 0, 0, 0, 0))

    def heartbeat(self) -> bytes:
        return self.pack(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                           0, 0, mavlink.MAV_STATE_ACTIVE, 3))

    def timesync(self, ts1) -> bytes:
        return self.pack(mavlink.MAVLink_timesync_message(0, ts1))

    def ping(self, t_us, seq) -> bytes:
        return self.pack(mavlink.MAVLink_ping_message(t_us, seq, 0, 0))


class ScriptedStage:
    """The firmware on a fake board. ``cost_us_per_byte``: CPU time a byte costs to read and parse,
    charged on the stage's clock inside the read (a flood then really costs the stage time)."""

    def __init__(self, cfg=None, key=KEY, ticks0=0, cost_us_per_byte=0):
        self.board = fake_machine.FakeBoard()
        self.clock = fake_machine.Clock(ticks0)
        self.fw = stage_board.build(self.board, self.clock, cfg or stage_cfg(), key)
        self.uart = self.board.uart
        if cost_us_per_byte:
            read = self.uart.read

            def costly_read(n=-1):
                data = read(n)
                if data:
                    self.clock.advance_us(len(data) * cost_us_per_byte)
                return data
            self.uart.read = costly_read
        self.tx = []
        self.parser = mavlink.MAVLink(None)

    def step(self, dt_us=1000, rx=b""):
        self.clock.advance_us(int(round(dt_us)))
        if rx:
            self.uart.inject(rx)
        self.fw.step()
        self.tx += self.uart.take_tx()
        return self.pulses()

    def pulses(self):
        return [self.board.pwms[p].duty_ns() / 1000.0 for p in stage_pins.ESC]

    def received(self, mtype=None):
        """What the stage sent, decoded by pymavlink."""
        out = []
        for f in self.tx:
            out += self.parser.parse_buffer(f) or []
        self.tx = []
        return [m for m in out if mtype is None or m.get_type() == mtype]

    @property
    def state(self):
        return self.fw.state


__all__ = ["KEY", "OTHER_KEY", "Gcs", "ScriptedStage", "stage_cfg", "stage_core"]
