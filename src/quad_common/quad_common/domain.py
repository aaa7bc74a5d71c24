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
            try:
                return json.loads(os.pread(fd, 4096, 0).decode() or "{}") or {"pid": None, "purpose": "?"}
            except ValueError:
                return {"pid": None, "purpose": "?"}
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


def _try(domain: int, purpose: str) -> DomainLease | None:
    path = lock_dir() / f"domain_{domain}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        os.close(fd)
        if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            return None
        raise
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps({"pid": os.getpid(), "purpose": purpose, "since": time.time()}).encode(), 0)
    return DomainLease(domain, fd, purpose)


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
