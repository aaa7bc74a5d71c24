"""`quadfly flight --real` and its console driven through a pseudo-terminal, against real nodes over DDS:
the HIL bench (sim in real time + the emulated stage firmware behind the link shaper's pty at 57 600 baud)
stands in for the vehicle; flight --real starts bridge, controller and recorder on the test's domain,
prints its preflight report, acknowledges it and hands over the console. Keys arm and take off; the
controller is SIGKILLed; the kill key must still bring the stage to minimum pulses (the bridge's ~/kill),
and the screen must say the controller is not responding. Measured: key press to minimum pulses at the
stage (its ~/stage_pulses as the probe receives it: an upper bound)."""
import json
import os
import pty
import re
import select
import signal
import subprocess
import time

import pytest

from quad_common.domain import realtime_turn
from std_msgs.msg import Float64MultiArray

from helpers import CONFIG, ROOT
from quad_bringup import fly
from quad_bringup.processes import NodeSpec, ProcessGroup
from quad_bridge.mavlink_link import write_key_file
from ros_helpers import Probe, new_domain_id, ros_env

pytestmark = pytest.mark.timeout(300)
SIM = [CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml", CONFIG / "sim_hil.yaml"]


class Screen:
    def __init__(self, fd, proc):
        self.fd, self.proc, self.text = fd, proc, ""

    def read(self, seconds=0.1):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            r, _, _ = select.select([self.fd], [], [], 0.02)
            if r:
                try:
                    self.text += os.read(self.fd, 65536).decode(errors="replace")
                except OSError:
                    return

    def wait(self, pattern, timeout_s, probe=None):
        end = time.monotonic() + timeout_s
        while not re.search(pattern, self.text):
            if time.monotonic() > end or self.proc.poll() is not None:
                raise TimeoutError(f"{pattern!r} not on screen within {timeout_s} s; screen:\n{self.text[-3000:]}")
            self.read(0.05)
            if probe is not None:
                probe.spin(0.01)

    def last_frame(self):
        return self.text.rsplit("\x1b[H\x1b[2J", 1)[-1]


@pytest.fixture
def realtime_turn_held():
    """A real-time bench takes the host's real-time turn, as quadfly fly --hil does (quad_common.domain)."""
    turn = realtime_turn("test_teleop_ros bench", print)
    yield
    if turn is not None:
        turn.release()


def test_console_kill_with_the_controller_dead(tmp_path, realtime_turn_held):
    domain = new_domain_id()
    env = ros_env(domain)
    key = tmp_path / "link.key"
    write_key_file(key)
    group = ProcessGroup(tmp_path / "bench", env)
    master = None
    proc = None
    probe = None
    try:
        bridge_over, stage_over = fly.start_hil(group, tmp_path, fly.HilSpec(link="serial", baud=57600), key)
        group.start(NodeSpec("quad_sim", "quad_sim", SIM, stage_over))
        probe = Probe(domain, "teleop_probe")
        pulses = []
        probe.node.create_subscription(Float64MultiArray, "/quad_sim/stage_pulses",
                                       lambda m: pulses.append((time.monotonic(), list(m.data))), 50)
        master, slave = pty.openpty()
        out = tmp_path / "flight"
        proc = subprocess.Popen([str(ROOT / "quadfly"), "flight", "--real", "--rigid-body", "quad",
                                 "--serial-port", bridge_over["link.serial_device"], "--key", str(key),
                                 "--out", str(out), "--domain-id", str(domain)],
                                stdin=slave, stdout=slave, stderr=slave, env=env, start_new_session=True)
        os.close(slave)
        scr = Screen(master, proc)
        scr.wait(r"PREFLIGHT PASSED", 120, probe)
        scr.wait(r"quadfly teleop", 20, probe)
        rep = json.loads((out / "preflight.json").read_text())
        assert rep["passed"] and rep["acknowledged"].startswith("preflight acknowledged")
        assert {r["name"] for r in rep["rows"]} >= {"mocap_rate", "link_rtt", "link_loss", "stage_heartbeat", "battery"}
        assert all(len(f["sha256"]) == 64 for f in rep["params_files"])
        os.write(master, b"a")
        scr.wait(r"arm: accepted", 20, probe)
        os.write(master, b"t")
        scr.wait(r"takeoff: accepted", 20, probe)
        scr.wait(r"state +FLYING", 30, probe)
        pids = json.loads((out / "pids.json").read_text())
        os.killpg(pids["sosm_controller"], signal.SIGKILL)
        probe.spin(0.3)
        t_key = time.monotonic()
        os.write(master, b"k")
        probe.spin_until(lambda: any(t > t_key and p == [1000.0] * 4 for t, p in pulses), 60, "minimum pulses")
        latency = min(t for t, p in pulses if t > t_key and p == [1000.0] * 4) - t_key
        scr.wait(r"KILL bridge: done", 30, probe)
        scr.wait(r"NOT RESPONDING", 30, probe)
        print(f"console kill key -> minimum pulses at the stage {latency * 1e3:.1f} ms (controller SIGKILLed first, "
              f"pty link through the shaper at 57 600 baud)")
        # Tens of milliseconds in fact (34-52 ms on 2026-12-22, quiet host). The bound is not tighter because
        # a SIGKILLed participant can leave Fast DDS's shared-memory port of its readers locked: every process
        # publishing to it (the bridge's vehicle_state, the sim's poses) then blocks ~1 s at a time until Fast
        # DDS gives the port up (loop_stalls_blocked of 1.00-1.16 s in the sim and the bridge at once; one
        # kill in 6 alone took 0.74 s, one beside a second suite 1.87 s). docs/real-flight.md, "Known limits".
        # So it is a measurement; a kill that does not act fails the spin_until above.
        probe.spin(1.0)
        assert all(p == [1000.0] * 4 for t, p in pulses if t > t_key + latency + 0.3)
        os.write(master, b"q")
        assert proc.wait(60) == 0
    finally:
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
        if probe is not None:
            probe.close()
        group.stop_all()
        if master is not None:
            os.close(master)
