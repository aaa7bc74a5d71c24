"""Host-wide ROS domain leases (quad_common.domain): two flights on one host never share a domain."""
import subprocess
import sys
import textwrap

import pytest

from quad_common import domain


@pytest.fixture()
def lockdir(tmp_path, monkeypatch):
    monkeypatch.setenv("QUAD_DOMAIN_LOCK_DIR", str(tmp_path / "locks"))
    return tmp_path / "locks"


def _child(code: str, lockdir) -> subprocess.Popen:
    env_code = f"import os; os.environ['QUAD_DOMAIN_LOCK_DIR'] = {str(lockdir)!r}\n" + textwrap.dedent(code)
    return subprocess.Popen([sys.executable, "-c", env_code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_a_domain_held_by_another_process_is_refused_with_its_holder_and_freed_when_it_dies(lockdir):
    other = _child("""
        from quad_common.domain import lease
        lz = lease("real flight", 7)
        print("held", flush=True)
        input()
    """, lockdir)
    try:
        assert other.stdout.readline().strip() == "held"
        with pytest.raises(domain.DomainBusy, match=rf"domain 7 .* pid {other.pid} \(real flight\)"):
            domain.lease("quadfly fly", 7)
        assert domain.holder(7)["purpose"] == "real flight"
        # a free choice never lands on it
        got = [domain.lease("t", pool=range(6, 9)) for _ in range(2)]
        assert sorted(g.domain for g in got) == [6, 8]
        with pytest.raises(domain.DomainBusy, match="every ROS domain in 6..8"):
            domain.lease("t", pool=range(6, 9))
    finally:
        other.kill()
        other.wait()
    assert domain.holder(7) is None          # the kernel dropped the lock with the process
    domain.lease("quadfly fly", 7).release()


def test_a_domain_leased_by_a_process_is_handed_down_to_its_children_only(lockdir):
    mine = domain.lease("test", 9)
    child = _child("""
        from quad_common.domain import lease
        lz = lease("quadfly fly", 9)
        print(lz.domain)
    """, lockdir)
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert out.strip() == "9"
    assert domain.holder(9)["pid"] is not None      # still ours after the child left
    mine.release()
    assert domain.holder(9) is None


def test_released_leases_go_back_to_the_pool(lockdir):
    a = domain.lease("t", pool=range(3, 4))
    with pytest.raises(domain.DomainBusy):
        domain.lease("t2", pool=range(3, 4))
    a.release()
    assert domain.lease("t2", pool=range(3, 4)).domain == 3


LOCAL = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def test_discovery_beyond_this_host_and_domain_0_are_named():
    assert domain.discovery_problem(5, LOCAL) is None
    assert domain.discovery_problem(5, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "off"}) is None
    assert domain.discovery_problem(5, {"ROS_LOCALHOST_ONLY": "1"}) is None            # the deprecated form
    assert "SUBNET" in domain.discovery_problem(5, {})                                  # Jazzy's default
    assert "SUBNET" in domain.discovery_problem(5, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                                                    "ROS_LOCALHOST_ONLY": "1"})         # the range wins
    assert "ROS_STATIC_PEERS=10.0.0.7" in domain.discovery_problem(5, dict(LOCAL, ROS_STATIC_PEERS="10.0.0.7"))
    assert "domain 0" in domain.discovery_problem(0, LOCAL)


def test_a_simulation_refuses_a_real_flights_domain_and_leases_a_free_one(lockdir):
    real = _child("""
        from quad_common.domain import lease, REAL_FLIGHT
        lz = lease(REAL_FLIGHT, 11)
        print("held", flush=True)
        input()
    """, lockdir)
    try:
        assert real.stdout.readline().strip() == "held"
        for allow in (False, True):             # the override lifts the network checks, never this one
            with pytest.raises(domain.NotIsolated, match=rf"domain 11 is held by a real flight .*pid {real.pid}"):
                domain.guard_simulation(11, LOCAL, allow)
    finally:
        real.kill()
        real.wait()
    with pytest.raises(domain.NotIsolated, match="SUBNET.*allow_network_discovery"):
        domain.guard_simulation(12, {}, False)
    assert domain.guard_simulation(12, {}, True) is not None        # an explicit override
    sim = _child("""
        from quad_common.domain import guard_simulation
        lz = guard_simulation(13, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, False)
        print(lz.domain, flush=True)
        input()
    """, lockdir)
    try:
        assert sim.stdout.readline().strip() == "13"
        assert domain.holder(13)["purpose"] == domain.SIMULATION
        with pytest.raises(domain.DomainBusy, match=r"simulation \(quad_sim\)"):
            domain.lease(domain.REAL_FLIGHT, 13)     # while the sim runs, a real flight cannot take its domain
    finally:
        sim.kill()
        sim.wait()
    # a domain another (simulated) flight holds is shared: the sim joins it without a lease of its own
    flight = _child("""
        from quad_common.domain import lease
        lz = lease("quadfly fly", 14)
        print("held", flush=True)
        input()
    """, lockdir)
    try:
        assert flight.stdout.readline().strip() == "held"
        assert domain.guard_simulation(14, LOCAL, False) is None
    finally:
        flight.kill()
        flight.wait()


def test_real_time_flights_take_turns_on_a_host(lockdir, monkeypatch):
    """A second real-time flight waits, says for whom, and gets the turn once the first is over (its
    process ended: the kernel drops the flock); QUAD_REALTIME_TURNS=0 does not wait."""
    other = _child("""
        from quad_common.domain import realtime_turn
        t = realtime_turn("quadfly fly --hil")
        print("held", flush=True)
        input()
    """, lockdir)
    try:
        assert other.stdout.readline().strip() == "held"
        monkeypatch.setenv("QUAD_REALTIME_TURNS", "0")
        assert domain.realtime_turn("skipped") is None
        monkeypatch.setenv("QUAD_REALTIME_TURNS", "1")
        said = []

        def say(text):
            said.append(text)
            other.stdin.write("\n")          # the first flight ends once the second is seen waiting
            other.stdin.flush()
        turn = domain.realtime_turn("second", say)
        assert other.wait(timeout=30) == 0
        assert len(said) == 1 and f"pid {other.pid}" in said[0] and "quadfly fly --hil" in said[0]
        turn.release()
    finally:
        other.kill()
        other.wait()
