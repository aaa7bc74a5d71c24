"""quad_bringup.processes: the scheduling each class of node gets, read back from the kernel
(sched_getscheduler per thread, getpriority), on a child that starts a thread after its promotion.
Needs the privilege the real-time class asks for (root or CAP_SYS_NICE, as CI has); without it the
fallback is what is checked."""
import os
import sys
import time

import pytest

from quad_bringup.processes import REALTIME_FIFO_PRIORITY, NodeSpec, ProcessGroup

CHILD = ("import threading, time\n"
         "time.sleep(1.0)\n"
         "threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
         "time.sleep(30)\n")


def _threads(pid):
    return [int(t) for t in os.listdir(f"/proc/{pid}/task")]


def _fifo_allowed() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.fixture
def group(tmp_path):
    g = ProcessGroup(tmp_path / "logs", dict(os.environ))
    yield g
    g.stop_all(grace_s=1.0)


def test_realtime_is_niced_and_its_python_stays_time_sharing(group, monkeypatch):
    """A realtime process without DDS threads: nice -10, and promotion leaves its threads' class alone
    (the whole chain at SCHED_FIFO was dropped: processes.py)."""
    monkeypatch.delenv("QUAD_REALTIME_SCHED", raising=False)
    p = group.start_argv("child", [sys.executable, "-c", CHILD], sched="realtime")
    assert os.getpriority(os.PRIO_PROCESS, p.pid) == -10 or group.applied["child"].startswith("nice 0")
    applied = group.promote_realtime()
    deadline = time.monotonic() + 60.0
    while len(_threads(p.pid)) < 2 and time.monotonic() < deadline:     # the thread started after promotion
        time.sleep(0.05)
    for tid in _threads(p.pid):
        assert os.sched_getscheduler(tid) == os.SCHED_OTHER
    assert "SCHED_FIFO 10" not in applied["child"]            # no DDS threads: nothing promoted


def test_quad_realtime_sched_nice_keeps_the_niceness(group, monkeypatch):
    monkeypatch.setenv("QUAD_REALTIME_SCHED", "nice")
    p = group.start_argv("child", [sys.executable, "-c", CHILD], sched="realtime")
    group.promote_realtime()
    assert os.sched_getscheduler(p.pid) == os.SCHED_OTHER
    assert group.applied["child"] in ("nice -10", "nice 0 (a negative niceness refused)")


def test_background_yields_and_normal_is_left_alone(group):
    b = group.start_argv("bg", [sys.executable, "-c", "import time; time.sleep(30)"], sched="background")
    n = group.start_argv("n", [sys.executable, "-c", "import time; time.sleep(30)"])
    assert os.getpriority(os.PRIO_PROCESS, b.pid) == 10 and group.applied["bg"] == "nice 10"
    assert os.getpriority(os.PRIO_PROCESS, n.pid) == os.getpriority(os.PRIO_PROCESS, 0)
    assert group.applied["n"] == "default"
    assert group.promote_realtime() == {}


@pytest.mark.parametrize("bad", ["fast", "", "FIFO"])
def test_a_bad_class_or_setting_is_refused_with_its_value(group, monkeypatch, bad):
    with pytest.raises(ValueError, match=repr(bad)):
        NodeSpec("x", "quad_sim", sched=bad)
    with pytest.raises(ValueError, match=repr(bad)):
        group.start_argv("x", [sys.executable, "-c", "pass"], sched=bad)
    group.start_argv("rt", [sys.executable, "-c", "import time; time.sleep(30)"], sched="realtime")
    monkeypatch.setenv("QUAD_REALTIME_SCHED", bad)
    with pytest.raises(ValueError, match="QUAD_REALTIME_SCHED"):
        group.promote_realtime()


def test_the_dds_threads_of_a_non_realtime_participant_are_promoted_its_python_is_not(group, monkeypatch):
    """A real rclpy participant (Fast DDS names its threads dds.*): a recorder-like process in a group
    with a real-time one. Its transport threads must not be preempted holding a shared-memory port lock
    that the real-time nodes wait for; its Python stays in its class."""
    from ros_helpers import new_domain_id
    monkeypatch.delenv("QUAD_REALTIME_SCHED", raising=False)
    if not _fifo_allowed():
        pytest.skip("SCHED_FIFO not permitted on this host (the fallback is tested above)")
    env = dict(os.environ, ROS_DOMAIN_ID=str(new_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    group.env = env
    group.start_argv("rt", [sys.executable, "-c", "import time; time.sleep(60)"], sched="realtime")
    rec = group.start_argv("participant", [sys.executable, "-c",
                                           "import rclpy, time\nrclpy.init()\nn = rclpy.create_node('p')\n"
                                           "print('up', flush=True)\ntime.sleep(60)\n"], sched="background")
    deadline = time.monotonic() + 90.0
    while "up" not in (group.log_dir / "participant.log").read_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    applied = group.promote_realtime()
    assert "its DDS threads SCHED_FIFO" in applied["participant"], applied
    names = {tid: open(f"/proc/{rec.pid}/task/{tid}/comm").read().strip() for tid in _threads(rec.pid)}
    dds = [t for t, n in names.items() if n.startswith("dds.")]
    assert dds, names
    for tid in dds:
        assert os.sched_getscheduler(tid) == os.SCHED_FIFO, names[tid]
        assert os.sched_getparam(tid).sched_priority == REALTIME_FIFO_PRIORITY
    assert os.sched_getscheduler(rec.pid) == os.SCHED_OTHER          # its Python main thread
    assert os.getpriority(os.PRIO_PROCESS, rec.pid) == 10
