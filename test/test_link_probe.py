"""The link's round trip: the meter's statistics against hand-computed values, the bridge's in-flight
TIMESYNC against the stage firmware, and ``quadfly link probe`` over the pty link through the shaper
at 57 600 baud with a configured latency, against the emulated stage firmware (the stage's own code)."""
import dataclasses
import statistics
import subprocess
import threading
import time

import numpy as np
import pytest

from helpers import CONFIG, sim_params
from quad_bringup import config, link_probe
from quad_bringup.cli import _tools_params
from quad_bringup.processes import executable
from quad_bridge.bridge import Bridge
from quad_bridge.link_latency import RttMeter, percentile
from quad_bridge.mavlink_link import Endpoint, open_transport, write_key_file
from quad_sim_node.pwm_stage import EmulatedStage, firmware_config
from stage_helpers import SequencedUdp

KEY = bytes(range(32))


def test_percentile_is_numpys_linear_rule():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 60):
        v = sorted(rng.random(n).tolist())
        for q in (0.0, 0.5, 0.95, 1.0):
            assert percentile(v, q) == pytest.approx(float(np.percentile(v, 100 * q)), abs=1e-15)


def test_meter_counts_answers_losses_and_ignores_strangers():
    m = RttMeter(timeout_s=0.5, window=4)
    a = m.request(10.0)
    b = m.request(10.1)
    assert a != b
    assert m.answer(a, 10.03) == pytest.approx(0.03)
    assert m.answer(a, 10.04) is None and m.unmatched == 1          # a duplicate answer
    assert m.answer(12345, 10.05) is None and m.unmatched == 2      # another's request
    m.request(10.7)                                                   # b (sent at 10.1) is now lost
    st = m.stats()
    assert (st.answered, st.lost) == (1, 1) and st.loss == 0.5
    assert st.one_way_s == pytest.approx(0.015)
    for t, rtt in ((11.0, 0.01), (11.1, 0.05), (11.2, 0.02)):
        m.answer(m.request(t), t + rtt)
    st = m.stats()                          # window 4: only the last four outcomes count
    assert st.answered + st.lost == 4
    with pytest.raises(ValueError, match="timeout_s"):
        RttMeter(0.0, 4)


class UdpPair:
    def __init__(self):
        self.tb = open_transport("udp", udp_local="127.0.0.1:0")
        self.tv = open_transport("udp", udp_local="127.0.0.1:0", udp_remote=f"127.0.0.1:{self.tb.local_port}")
        self.tb.remote = ("127.0.0.1", self.tv.local_port)


def emulated_stage(transport):
    sp = sim_params()
    link = dataclasses.replace(sp.stage_link, require_signed=True)
    return EmulatedStage(firmware_config(sp.stage, link), sp.stage_board, transport, KEY)


def test_the_bridge_measures_the_round_trip_to_the_stage_firmware():
    """In flight, one TIMESYNC every timesync_period_s (0.05 s here); the firmware answers; the bridge's
    one-way estimate is half the median RTT it measured, and vehicle_state carries it."""
    pair = UdpPair()
    tb, tv = SequencedUdp.pair(pair.tb, pair.tv)
    bp = config.load_bridge([CONFIG / "bridge.yaml"])
    bp = dataclasses.replace(bp, timesync_period_s=0.1)
    b = Bridge(bp, Endpoint(tb, 255, 190, KEY, 1, True))
    stage = emulated_stage(tv)
    t0 = time.monotonic()
    assert b.vehicle_state(t0)["link_latency_s"] is None
    # both ends on one clock that advances 2 ms a loop, whatever the host does meanwhile; each end reads
    # only once all the other has sent is in (SequencedUdp), so a loop's request is read by the stage as
    # it steps, and its answer by the bridge at the next loop's tick: 2 ms, every one
    for k in range(750):                                    # 1.5 s
        now = t0 + 0.002 * k
        b.tick(now)
        stage.step(now)
    st = b.rtt.stats()
    # a request every 0.1 s from t0: 15, each answered one loop later (the first at the stage's boot,
    # its time 0, once sent with tc1 = 0, which reads as a request, and lost)
    assert (b.rtt.sent, st.answered, st.lost, b.rtt.pending) == (15, 15, 0, 0)
    assert stage.counters["timesync"] == st.answered
    assert st.min_s == pytest.approx(0.002, abs=1e-9) and st.max_s == pytest.approx(0.002, abs=1e-9)
    assert b.link_latency_s == pytest.approx(st.median_s / 2)
    assert b.vehicle_state(now)["link_latency_s"] == b.link_latency_s


def test_link_probe_over_the_shaped_pty_at_57600_baud(tmp_path):
    """Shaper: 57 600 baud, 20 ms one way. A signed request is ~39 B as sent (10 header + 16 payload less
    its trailing zero bytes + 2 CRC + 13 signature), the stage's answer 43 B (an 18-byte payload ending in
    the target ids): ~14 ms on the wire, so the RTT is at least 2 × 20 ms + that. The stage steps every
    1 ms. Below that floor is impossible (the test fails if the shaper or the meter is wrong); above it
    a loaded machine's scheduler adds as much as it likes, so the rest is a measurement. The link loses
    nothing, and a request waits 10 s for its answer (a stalled stage thread is late, not lost): all 30."""
    latency = 0.02
    ready = tmp_path / "ready"
    a, bdev = tmp_path / "tty_bridge", tmp_path / "tty_vehicle"
    shaper = subprocess.Popen([executable("quad_link_shaper"), "pty", "--link-a", str(a), "--link-b", str(bdev),
                               "--ready-file", str(ready), "--baud", "57600", "--latency", str(latency)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    stop = threading.Event()
    try:
        end = time.monotonic() + 20
        while not ready.exists():
            assert time.monotonic() < end and shaper.poll() is None, "shaper did not start"
            time.sleep(0.05)
        stage = emulated_stage(open_transport("serial", serial_device=str(bdev), baud=57600))

        def run():
            while not stop.is_set():
                stage.step(time.monotonic())
                time.sleep(0.001)
        th = threading.Thread(target=run, daemon=True)
        th.start()
        key = tmp_path / "k"
        write_key_file(key, KEY)
        bp = config.load_bridge([CONFIG / "bridge.yaml"])
        link = dataclasses.replace(bp.link, transport="serial", serial_device=str(a), baud=57600, key_file=str(key))
        from quad_bridge.bridge_node import open_endpoint
        ep = open_endpoint(link)
        p = dataclasses.replace(_tools_params(link_probe.LinkProbeParams, "quadfly_link_probe", None), count=30,
                                interval_s=0.1, timeout_s=10.0)
        res = link_probe.probe(ep, p)
        request_b = ep.stats.frame_bytes["TIMESYNC"]
        ep.transport.close()
    finally:
        stop.set()
        shaper.terminate()
        shaper.wait(10)
    assert 30 <= request_b <= 41
    wire_s = (request_b + 43) / 5760.0 / 2          # the mean of the two directions
    floor = 2 * (latency + wire_s)
    rtts = [r for r in res["rtts_s"] if r is not None]
    print(f"link probe, pty through the shaper at 57 600 baud, {latency * 1e3:.0f} ms one way configured: RTT "
          f"min {res['rtt_min_s'] * 1e3:.1f} median {res['rtt_median_s'] * 1e3:.1f} p95 {res['rtt_p95_s'] * 1e3:.1f} "
          f"max {res['rtt_max_s'] * 1e3:.1f} ms (floor {floor * 1e3:.1f} ms), loss {res['loss']:.1%}; one way "
          f"{res['one_way_s'] * 1e3:.1f} ms against {(latency + wire_s) * 1e3:.1f} ms configured + wire")
    assert res["answered"] == 30 and res["heartbeats_heard"] >= 1
    assert res["rtt_min_s"] >= floor - 0.001
    assert res["rtt_median_s"] == pytest.approx(statistics.median(rtts))
    line = link_probe.gains_check_line(res, p, "config/controller_tracking_75hz_radio.yaml")
    assert f"--latency {p.mocap_latency_s:g} --link-latency {res['one_way_s']:.4f}" in line and "--rate 75" in line
    args = line.split()[1:]                      # the line is a command gains check takes as it is
    from quad_bringup.cli import build_parser
    ns = build_parser().parse_args(args)
    assert ns.link_latency == pytest.approx(res["one_way_s"], abs=1e-4) and ns.latency == p.mocap_latency_s
