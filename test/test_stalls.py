"""quad_common.stalls: a late periodic callback measured, and told apart: busy (the thread ran) or
not running (descheduled, or blocked in a system call). Oracles: hand-made clocks; with the real
clocks, only what holds on any host (a sleeping thread uses no CPU; a thread that spun for 0.1 s of
CPU time used it), no bound that a busy scheduler could break."""
import gc
import time

import pytest

from quad_common.stalls import StallMeter


def test_gaps_stalls_and_their_cause_from_given_clocks():
    m = StallMeter(0.01, stall_s=0.05, watch_gc=False)
    # (wall, thread cpu, runnable-but-waiting): on time, on time, a 0.2 s gap with neither (blocked),
    # a 0.1 s gap with 0.09 s of CPU (busy), a 0.15 s gap with 0.12 s waiting for a CPU
    for wall, cpu, wait in ((0.0, 0.0, 0.0), (0.01, 0.001, 0.0), (0.02, 0.002, 0.0), (0.22, 0.003, 0.001),
                            (0.32, 0.093, 0.002), (0.47, 0.095, 0.122), (0.48, 0.096, 0.122)):
        m.tick(wall, cpu, wait)
    assert m.max_gap_s == pytest.approx(0.2)
    assert m.max_gap_cpu_s == pytest.approx(0.001) and m.max_gap_wait_s == pytest.approx(0.001)
    assert (m.stalls, m.stalls_busy, m.stalls_waiting, m.stalls_blocked) == (3, 1, 1, 1)
    d = m.as_diagnostics()
    assert d["loop_max_gap_s"] == "0.2000" and d["loop_stalls"] == "3" and d["loop_stalls_blocked"] == "1"


def test_a_gap_at_the_threshold_is_not_a_stall():
    m = StallMeter(0.01, stall_s=0.05, watch_gc=False)
    m.tick(0.0, 0.0)
    m.tick(0.059, 0.0)
    assert m.stalls == 0 and m.max_gap_s == pytest.approx(0.059)


def test_real_clocks_a_sleep_uses_no_cpu_and_a_spin_does():
    m = StallMeter(0.001, stall_s=0.01, watch_gc=False)
    m.tick()
    time.sleep(0.1)
    m.tick()
    assert m.max_gap_s >= 0.1 and m.stalls == 1
    assert m.max_gap_cpu_s < 0.05            # sleeping: the thread's CPU clock stands (well under 0.05 s)
    assert m.stalls_blocked + m.stalls_waiting == 1      # a sleep is not busy (waiting: woken on a busy host)
    m.close()
    m = StallMeter(0.001, stall_s=0.01, watch_gc=False)      # its only gap the spin's (a loaded host can
    m.tick()                                                # stretch the sleep past the spin's 0.15 s)
    t0 = time.thread_time()
    while time.thread_time() - t0 < 0.15:
        pass
    m.tick()
    assert m.max_gap_s >= 0.15 and m.max_gap_cpu_s >= 0.15 and m.stalls == 1
    m.close()


def test_garbage_collections_are_timed_and_the_callback_removed():
    m = StallMeter(0.01)
    n = m.gc_collections
    gc.collect()
    assert m.gc_collections == n + 1 and m.gc_max_s >= 0.0
    m.close()
    gc.collect()
    assert m.gc_collections == n + 1


@pytest.mark.parametrize("field,value", [("period_s", 0.0), ("period_s", float("nan")), ("stall_s", -1.0)])
def test_bad_construction_names_the_field(field, value):
    kw = {"period_s": 0.01, "stall_s": 0.05, field: value}
    with pytest.raises(ValueError, match=field):
        StallMeter(kw["period_s"], kw["stall_s"], watch_gc=False)
