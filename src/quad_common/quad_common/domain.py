"""Host-wide leases of ROS 2 domain ids, so that two flights (or two test runs) on one host never share
a DDS domain. No ROS imports.

A lease is an exclusive ``flock`` on ``<lock dir>/domain_<id>.lock``, held for as long as the lease
object (normally: the process) lives; the kernel drops it when the process dies, so a crashed flight
never leaves a domain taken. The file records who holds it (pid, purpose), for the refusal message.

A domain leased by a process is also usable by its descendants: a test that leases a domain and
starts ``quadfly fly --domain-id N`` hands that domain down.

The pool is 1..101: ROS 2 recommends domain ids 0-101 on Linux (higher ids put DDS ports in the
ephemeral range), and 0, the default every ROS install starts on, is left to real flights.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import random
import time
from pathlib import Path

POOL = range(1, 102)


class DomainBusy(RuntimeError):
    """The domain is leased by another process on this host."""


def lock_dir() -> Path:
    d = Path(os.environ.get("QUAD_DOMAIN_LOCK_DIR") or "/tmp/quad_sosm_ros_domains")
    d.mkdir(parents=True, exist_ok=True)
    try:
        os.chmod(d, 0o1777)         # shared by every user of the host, like /tmp
    except OSError:
        pass
    return d


def _ancestors() -> set[int]:
    """This process and its ancestors (Linux /proc; elsewhere just this process)."""
    out, pid = set(), os.getpid()
    while pid > 1 and pid not in out:
        out.add(pid)
        try:
            with open(f"/proc/{pid}/stat") as f:
                pid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            break
    return out


def holder(domain: int) -> dict | None:
    """Who holds ``domain`` now ({pid, purpose, since}), or None when it is free."""
    path = lock_dir() / f"domain_{domain}.lock"
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise
            return _who(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


class DomainLease:
    """An exclusive lease of one domain id; ``release()`` (or process exit) gives it back."""

    def __init__(self, domain: int, fd: int | None, purpose: str):
        self.domain = domain
        self.purpose = purpose
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "DomainLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"DomainLease({self.domain}, {self.purpose!r})"


def _who(fd: int) -> dict:
    """The holder record of a lock file ({pid, purpose, since}; pid None when unreadable)."""
    try:
        return json.loads(os.pread(fd, 4096, 0).decode() or "{}") or {"pid": None, "purpose": "?"}
    except ValueError:
        return {"pid": None, "purpose": "?"}


def _take(fd: int, purpose: str) -> bool:
    """An exclusive flock on the open lock file ``fd`` without waiting, with this process's holder record
    written into it; False while another process holds it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            return False
        raise
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps({"pid": os.getpid(), "purpose": purpose, "since": time.time()}).encode(), 0)
    return True


def _try(domain: int, purpose: str) -> DomainLease | None:
    fd = os.open(lock_dir() / f"domain_{domain}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        if _take(fd, purpose):
            return DomainLease(domain, fd, purpose)
    except OSError:
        os.close(fd)
        raise
    os.close(fd)
    return None


def realtime_turn(purpose: str, say=None, timeout_s: float = 1800.0) -> DomainLease | None:
    """A turn for a real-time simulated flight (HIL): such flights on one host take turns, because two at
    once starve each other's loops (two test suites on 2 cores: motion-capture stalls, lost vehicles),
    while lockstep flights, which slow down instead, run beside them. Blocks until the host's turn is free
    (``say(text)`` once while waiting); ``QUAD_REALTIME_TURNS=0`` skips it (a host with cores to spare).
    Real flights never wait for it. Returns the held turn (``release()``), or None when skipped."""
    if os.environ.get("QUAD_REALTIME_TURNS", "1") == "0":
        return None
    fd = os.open(lock_dir() / "realtime.lock", os.O_RDWR | os.O_CREAT, 0o666)
    deadline = time.monotonic() + timeout_s
    told = False
    while True:
        try:
            if _take(fd, purpose):
                break
        except OSError:
            os.close(fd)
            raise
        if not told and say is not None:
            who = _who(fd)
            say(f"[fly] waiting for the real-time flight on this host to end (pid {who.get('pid', '?')}, "
                f"{who.get('purpose', '?')}): real-time flights take turns (QUAD_REALTIME_TURNS=0: do not)")
            told = True
        if time.monotonic() > deadline:
            os.close(fd)
            raise DomainBusy(f"a real-time flight held this host's turn for more than {timeout_s:.0f} s")
        time.sleep(0.2)
    return DomainLease(-1, fd, purpose)


def lease(purpose: str, domain: int | None = None, pool: range = POOL) -> DomainLease:
    """Lease ``domain``, or the first free id of ``pool`` from a random start.

    An explicit ``domain`` held by this process or one of its ancestors is handed down (the returned
    lease then owns nothing); held by anyone else it raises ``DomainBusy`` naming the holder.
    """
    if domain is not None:
        if not 0 <= domain <= 232:
            raise ValueError(f"ROS domain id {domain}: must be in 0..232")
        got = _try(domain, purpose)
        if got is not None:
            return got
        h = holder(domain) or {}
        if h.get("pid") in _ancestors():
            return DomainLease(domain, None, purpose)
        raise DomainBusy(f"ROS domain {domain} is in use on this host by pid {h.get('pid')} "
                         f"({h.get('purpose', '?')}): pick another, or let it choose a free one")
    ids = list(pool)
    start = random.randrange(len(ids))
    for d in ids[start:] + ids[:start]:
        got = _try(d, purpose)
        if got is not None:
            return got
    raise DomainBusy(f"every ROS domain in {pool.start}..{pool.stop - 1} is leased on this host")


REAL_FLIGHT = "real flight"     # the purpose a real vehicle's flight leases its domain with
SIMULATION = "simulation (quad_sim)"
LOCAL_RANGES = ("LOCALHOST", "OFF")


class NotIsolated(RuntimeError):
    """A simulator must not start here: its impersonated motion capture could reach a real flight."""


def discovery_problem(domain: int, env) -> str | None:
    """Why DDS traffic on ``domain`` with the environment ``env`` could leave this host, or None.

    Jazzy discovers on the subnet unless ROS_AUTOMATIC_DISCOVERY_RANGE says LOCALHOST (or OFF), or the
    deprecated ROS_LOCALHOST_ONLY=1 stands in for an unset range; ROS_STATIC_PEERS adds hosts even then.
    Domain 0 is where every ROS install starts: a real flight started by hand is there."""
    rng = (env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "").strip().upper()
    if not rng and (env.get("ROS_LOCALHOST_ONLY") or "").strip() == "1":
        rng = "LOCALHOST"
    if rng not in LOCAL_RANGES:
        return f"ROS_AUTOMATIC_DISCOVERY_RANGE={rng or '(unset: SUBNET)'} reaches other hosts: set it to LOCALHOST"
    peers = (env.get("ROS_STATIC_PEERS") or "").strip()
    if peers:
        return f"ROS_STATIC_PEERS={peers} reaches other hosts: unset it"
    if domain == 0:
        return "ROS domain 0 is the default of every ROS install, a real flight's included: set ROS_DOMAIN_ID " \
               "to a domain of the simulation's own (quadfly fly leases one)"
    return None


def guard_simulation(domain: int, env, allow_network: bool) -> DomainLease | None:
    """The checks a simulator that impersonates vrpn_mocap makes before it publishes anything.

    A domain a real flight holds on this host is always refused; discovery beyond this host (and domain 0)
    only with ``allow_network`` (a HIL bench spread over several hosts, never with a vehicle on the
    network). A free domain is then leased for the simulation's lifetime, so that a real flight cannot
    take it while the sim runs; one held by a test or a ``quadfly fly`` (the sim's own parent, or a
    flight it joins) is shared. Raises NotIsolated with the reason."""
    def real_flight() -> None:
        h = holder(domain)
        if h and h.get("purpose") == REAL_FLIGHT:
            raise NotIsolated(f"ROS domain {domain} is held by a real flight on this host (pid {h.get('pid')}): "
                              "a simulator there would feed its controller fake motion capture")
    real_flight()
    if not allow_network:
        why = discovery_problem(domain, env)
        if why:
            raise NotIsolated(f"{why} (allow_network_discovery: true overrides this, for a HIL bench whose "
                              "nodes run on several hosts of a network without a real vehicle)")
    try:
        got = lease(SIMULATION, domain)
    except DomainBusy:
        got = None
    real_flight()                       # taken between the two looks
    return got
