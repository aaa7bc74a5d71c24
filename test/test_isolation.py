"""A simulated flight never talks to another flight: `quadfly fly` leases a ROS domain of its own (an
inherited ROS_DOMAIN_ID is ignored), and the simulator, which impersonates vrpn_mocap, refuses to start
on a real flight's domain or with discovery beyond this host (quad_common.domain)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

import ros_helpers
from helpers import CONFIG, ROOT
from quad_common.domain import REAL_FLIGHT, lease
from ros_helpers import new_domain_id, ros_env

pytestmark = pytest.mark.timeout(300)
SHORT = ROOT / "test" / "missions" / "hil_short.yaml"
SIM_ARGS = ["--ros-args", "--params-file", str(CONFIG / "paper_vehicle.yaml"), "--params-file",
            str(CONFIG / "sim_flight.yaml")]


def run_sim(env: dict, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(sys.executable).parent / "quad_sim"), *SIM_ARGS, *extra], env=env,
                          capture_output=True, text=True, timeout=60)


def test_the_sim_refuses_a_real_flights_domain_and_discovery_beyond_this_host():
    real = lease(REAL_FLIGHT)                  # what a real flight's bringup holds while it flies
    ros_helpers.LEASES.append(real)
    r = run_sim(ros_env(real.domain))
    assert r.returncode == 2 and f"ROS domain {real.domain} is held by a real flight" in r.stderr, r.stderr
    r = run_sim(ros_env(real.domain), "-p", "allow_network_discovery:=true")     # no override for this one
    assert r.returncode == 2 and "held by a real flight" in r.stderr, r.stderr
    env = dict(ros_env(new_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    r = run_sim(env)
    assert r.returncode == 2 and "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET reaches other hosts" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_two_flights_at_once_each_fly_their_own_mission(tmp_path):
    """Both inherit the same ROS_DOMAIN_ID (once, B's arm request reached A's controller that way); each
    must lease a domain of its own and fly its own mission: one arm, one take-off, one landing, one
    disarm in each controller's log, and both missions successful."""
    inherited = new_domain_id()
    env = dict(ros_env(inherited))
    procs = {k: subprocess.Popen([sys.executable, "-m", "quad_bringup.cli", "fly", "--out", str(tmp_path / k),
                                  "--quiet", "--no-record", "--mission", str(SHORT)],
                                 env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k in ("a", "b")}
    results = {k: p.communicate(timeout=280) for k, p in procs.items()}
    summaries = {}
    for k, p in procs.items():
        out, err = results[k]
        assert p.returncode == 0, out + err
        assert f"ROS_DOMAIN_ID={inherited} from the environment ignored" in err
        summaries[k] = json.loads((tmp_path / k / "summary.json").read_text())
        assert summaries[k]["result"] == "success", summaries[k]["reason"]
        log = (tmp_path / k / "logs" / "sosm_controller.log").read_text()
        for request in ("arm", "takeoff", "land", "disarm"):
            assert log.count(f"]: {request}: ") == 1, (k, request, log)
    domains = {s["ros_domain_id"] for s in summaries.values()}
    assert len(domains) == 2 and inherited not in domains
