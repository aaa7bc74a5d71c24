"""``quadfly link probe``: the vehicle link's round trip, measured with the bridge not running. No ROS.

The link is opened as the bridge opens it (its params file: transport, device, baud, key, ids), then
``count`` TIMESYNC requests are sent ``interval_s`` apart (quad_bridge.link_latency: the stage echoes
our ts1), each lost when unanswered within ``timeout_s``. A HEARTBEAT is sent with them (the stage
wants a living ground station). The result: RTT min / median / p95 / max, loss, the one-way latency
(RTT median / 2) and the ``gains check`` line at the loop's whole latency: the motion capture's (its
server's own figure, ``mocap_latency_s``) plus the radio's one way.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from quad_common.config import ConfigError, Validated, param


@dataclass(frozen=True)
class LinkProbeParams(Validated):
    count: int = param("TIMESYNC exchanges", "", lo=1, hi=100000)
    interval_s: float = param("time between two requests (57 600 baud: a request and its answer are 120 B, "
                              "21 ms on the wire)", "s", lo=0.01, hi=10.0)
    timeout_s: float = param("a request not answered within this is lost", "s", lo=0.01, hi=10.0)
    mocap_latency_s: float = param("the motion capture's latency (its server reports it; Vicon/OptiTrack at "
                                   "100-360 Hz: a few ms); the radio's one way adds to it", "s", lo=0.0, hi=1.0)
    motor_lag_s: float = param("the motors' time constant for the gains check line", "s", lo=0.0, hi=1.0)
    rate_hz: float = param("the controller's rate (the motion capture's) for the gains check line", "Hz",
                           lo=1.0, hi=10000.0)


def probe(ep, p: LinkProbeParams, progress=None, clock=time.monotonic, sleep=time.sleep) -> dict:
    """Run the exchanges on an open ``quad_bridge.mavlink_link.Endpoint``; returns the statistics
    (``RttStats.as_dict()``) and every RTT [s] in order (None: lost)."""
    from quad_bridge.link_latency import RttMeter
    from quad_bridge.mavlink_link import mavlink
    meter = RttMeter(p.timeout_s, p.count)
    rtts: dict[int, float | None] = {}
    order: list[int] = []
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                           mavlink.MAV_STATE_ACTIVE, 3)
    heard = 0

    def pump(until_s: float) -> None:
        nonlocal heard
        while True:
            now = clock()
            for m in ep.receive():
                if m.get_type() == "TIMESYNC" and m.tc1 != 0:
                    rtt = meter.answer(m.ts1, now)
                    if rtt is not None:
                        rtts[m.ts1] = rtt
                elif m.get_type() == "HEARTBEAT":
                    heard += 1
            if now >= until_s:
                return
            sleep(min(0.0005, max(0.0, until_s - now)))

    t_next = clock()
    for i in range(p.count):
        pump(t_next)
        now = clock()
        if i % max(1, int(round(1.0 / p.interval_s))) == 0:
            ep.send(hb, now)
        ts1 = meter.request(now)
        order.append(ts1)
        ep.send(mavlink.MAVLink_timesync_message(0, ts1), now)
        t_next = now + p.interval_s
        if progress is not None and (i + 1) % max(1, p.count // 10) == 0:
            progress(i + 1, meter.stats())
    pump(clock() + p.timeout_s)
    meter.expire(clock() + 2 * p.timeout_s)
    st = meter.stats()
    return {**st.as_dict(), "sent": meter.sent, "unmatched": meter.unmatched, "heartbeats_heard": heard,
            "rtts_s": [rtts.get(t) for t in order]}


def gains_check_line(res: dict, p: LinkProbeParams, controller_file: str) -> str:
    if res["one_way_s"] is None:
        raise ConfigError("no TIMESYNC was answered: no latency to check the gains at (is the stage on, and are "
                          "the device, baud, key and ids those of the bridge file?)")
    # The radio's latency as --link-latency: the loop's delay is the sum either way, and a compensated file's
    # check then sees its predictor told its configured link latency while the true one is the measured.
    return (f"./quadfly gains check --controller {controller_file} --rate {p.rate_hz:g} --latency "
            f"{p.mocap_latency_s:g} --link-latency {res['one_way_s']:.4f} --motor-lag {p.motor_lag_s:g}")


def report(res: dict, p: LinkProbeParams, controller_file: str) -> str:
    ms = lambda v: "-" if v != v else f"{v * 1e3:.1f}"   # noqa: E731  (NaN: none answered)
    lines = [f"link probe: {res['sent']} TIMESYNC, {res['answered']} answered, {res['lost']} lost "
             f"(loss {res['loss']:.1%}), {res['heartbeats_heard']} stage heartbeats",
             f"RTT [ms]: min {ms(res['rtt_min_s'])}  median {ms(res['rtt_median_s'])}  p95 {ms(res['rtt_p95_s'])}  "
             f"max {ms(res['rtt_max_s'])}"]
    if res["one_way_s"] is not None:
        lines += [f"one-way latency (RTT median / 2): {res['one_way_s'] * 1e3:.1f} ms; with the motion capture's "
                  f"{p.mocap_latency_s * 1e3:.1f} ms the loop's latency is "
                  f"{(p.mocap_latency_s + res['one_way_s']) * 1e3:.1f} ms. Check the gains at it:",
                  "  " + gains_check_line(res, p, controller_file)]
    return "\n".join(lines)
