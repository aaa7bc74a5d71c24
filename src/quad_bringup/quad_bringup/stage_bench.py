"""The stage firmware driven by a script (no sockets, no wall clock): a fake board, a scripted ticks
clock, and a bridge-side sender built on pymavlink, an encoder independent of the firmware's. Used by
the tests and by `quadfly bench stage`, which measures the attack figures of docs/onboard-stage.md."""
from __future__ import annotations

import dataclasses
import platform
import random
import time

from quad_bridge.mavlink_link import mavlink
from quad_sim_node import fake_machine
from quad_sim_node.pwm_stage import firmware_config, stage_board, stage_pins

KEY = bytes(range(32))
OTHER_KEY = bytes([7]) * 32
TS0 = 400_000_000_000_000          # a signing timestamp [10 µs] in 2027
HOVER = (1480, 1480, 1520, 1520)
BAD_HEADERS = {"length 255": bytes([0xFD, 0xFF, 0, 0, 0, 255, 190, 70, 0, 0]),
               "plausible, signed, 63 B claimed": bytes([0xFD, 38, 1, 0, 0, 255, 190, 70, 0, 0])}


def stage_cfg(sim_files=None, **over) -> dict:
    """The firmware config of the simulator's stage (config/sim_flight.yaml), signed, with ``over``."""
    from . import config
    d = config.config_dir()
    p = config.load_sim_node(sim_files or [d / "paper_vehicle.yaml", d / "sim_flight.yaml"])
    cfg = firmware_config(p.stage, dataclasses.replace(p.stage_link, require_signed=True))
    cfg.update(over)
    return cfg


class Gcs:
    """Frames as the bridge sends them (system 255, component 190, link 1), signed with ``key``."""

    def __init__(self, key=KEY, sysid=255, compid=190, link_id=1, ts=TS0):
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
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
                    self.clock.advance_us(int(round(len(data) * cost_us_per_byte)))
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


def armed_stage(**kw):
    s = ScriptedStage(**kw)
    g = Gcs()
    s.step(rx=g.arm())
    s.step(13333, g.pulses(HOVER))
    return s, g


def flood_frames(n, rng):
    """Forged, signed pulse frames with good CRCs (each costs the stage a SHA-256) and garbage."""
    forger = Gcs(key=OTHER_KEY)
    return [forger.pulses((2000,) * 4) if k % 4 else bytes(rng.randrange(256) for _ in range(68)) for k in range(n)]


def flood_motors_off(cfg, cost_us_per_byte: float, flood_s: float = 1.5, seed: int = 6) -> dict:
    """The genuine stream stops and a flood of ~30 kB per ms starts: when are the motors at minimum,
    on the stage's clock, after the last genuine frame? And the longest loop step meanwhile."""
    s, g = armed_stage(cfg=cfg, cost_us_per_byte=cost_us_per_byte)
    t_last = s.fw.last_rx_us
    burst = b"".join(flood_frames(500, random.Random(seed)))
    off_us, longest = None, 0
    while s.fw.t_us - t_last < flood_s * 1e6:
        t0 = s.fw.t_us
        s.step(1000, burst)
        longest = max(longest, s.fw.t_us - t0)
        if off_us is None and s.pulses() == [float(cfg["pwm_min_us"])] * 4:
            off_us = s.fw.t_us - t_last
    return {"motors_off_after_s": None if off_us is None else off_us / 1e6, "longest_step_s": longest / 1e6,
            "state": s.state, "rejected": s.fw.rejected_counts(), "uart_overrun_bytes": s.uart.overrun_bytes}


def genuine_stream(n, g, bad_at, bad):
    return [(bad if k == bad_at else b"") + g.pulses((1100 + k, 1500, 1500, 1500)) for k in range(n)]


def bad_header_loss(header: bytes, n: int = 40, bad_at: int = 10) -> dict:
    """One injected header before a genuine frame in a 75 Hz stream of one frame per chunk: genuine
    frames lost by pymavlink's robust parser (the old stage's link layer) and by the firmware, and how
    many of the firmware's came a chunk late."""
    chunks = genuine_stream(n, Gcs(), bad_at, header)
    pym = mavlink.MAVLink(None)
    pym.robust_parsing = True
    before = sum(1 for c in chunks for m in (pym.parse_buffer(c) or []) if m.get_type() == "RC_CHANNELS_OVERRIDE")
    s = ScriptedStage()
    s.step(rx=Gcs(ts=TS0 - 10 ** 6).arm())
    late = 0
    for c in chunks:
        k = s.fw.counters["pulse_frames"]
        s.step(13333, c)
        late += s.fw.counters["pulse_frames"] == k
    return {"frames": n, "lost_pymavlink": n - before, "lost_stage": n - s.fw.counters["pulse_frames"],
            "late_stage": late, "last_pulse_us": s.pulses()[0]}


def bench_stage(cost_us_per_byte: float = 10.0) -> dict:
    """The figures of docs/onboard-stage.md: the flood deadline, one bad header, the firmware's step time."""
    res: dict = {"python": platform.python_version(), "machine": platform.machine(), "cost_us_per_byte": cost_us_per_byte}
    for n in (256, 4096):
        cfg = stage_cfg(rx_bytes_per_step=n, uart_rxbuf_bytes=8192)
        res[f"flood_rx_{n}"] = flood_motors_off(cfg, cost_us_per_byte)
    for name, h in BAD_HEADERS.items():
        res[f"bad_header {name}"] = bad_header_loss(h)
    s, g = armed_stage()
    n = 3000
    frames = [g.pulses(HOVER) for _ in range(n)]
    t0 = time.perf_counter()
    for f in frames:
        s.step(13333, f)
    res["cpython_step_with_frame_us"] = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        s.fw.step()
    res["cpython_step_idle_us"] = (time.perf_counter() - t0) / n * 1e6
    res["frame_bytes"] = len(frames[0])
    return res


def print_stage(res: dict) -> None:
    print(f"quadfly bench stage  (Python {res['python']}, {res['machine']}); parsing charged "
          f"{res['cost_us_per_byte']:g} µs/B on the stage's clock")
    for n in (256, 4096):
        r = res[f"flood_rx_{n}"]
        print(f"  flood after the last genuine frame, {n} B read per step: motors off after "
              f"{r['motors_off_after_s']:.4f} s (ramp_end_s 0.5), longest step {1e3 * r['longest_step_s']:.1f} ms")
    for name in BAD_HEADERS:
        r = res[f"bad_header {name}"]
        print(f"  one bad header ({name}): genuine frames lost {r['lost_pymavlink']}/{r['frames']} by pymavlink, "
              f"{r['lost_stage']}/{r['frames']} by the stage ({r['late_stage']} a frame late)")
    print(f"  firmware step under CPython: {res['cpython_step_with_frame_us']:.1f} µs with a {res['frame_bytes']} B frame, "
          f"{res['cpython_step_idle_us']:.1f} µs idle")
