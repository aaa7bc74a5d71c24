"""Parameters of the real nodes: a bad value or an unknown key in the params file stops the node at
start with the name and the value; a bad runtime set_parameters is refused and the old value kept."""
import subprocess

import pytest
from rcl_interfaces.msg import Parameter as ParamMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from std_msgs.msg import String

from helpers import CONFIG
from quad_bringup.processes import executable
from ros_helpers import LATCHED, Probe, new_domain_id, ros_env, wait_exit

pytestmark = pytest.mark.timeout(120)
CTRL = (CONFIG / "controller_flight_75hz.yaml").read_text()


def start_controller(params_file, domain, *extra):
    return subprocess.Popen([executable("sosm_controller"), "--ros-args", "--params-file", str(params_file), *extra],
                            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("old,new,words", [
    ("alpha: 9.0", "alpha: -9.0", ["gains.alpha", "-9.0"]),             # out of the descriptor's range
    ("alpha: 9.0", "alpha: 0.0", ["SosmGains.alpha = 0.0", "must be > 0"]),  # open bound: the dataclass
    ("alpha: 9.0", "alpha: fast", ["gains.alpha", "fast"]),               # wrong type
    ("kd_diag: [0.02, 0.02, 0.04]", "kd_diag: [0.02, 0.02]", ["SosmGains.kd_diag", "3 elements"]),
    ("alpha: 9.0", "alpha: 9.0\n      alpah: 9.0", ["unknown parameter", "gains.alpah"]),
    ("      l2: 4.0\n", "", ["missing parameter", "gains.l2"]),
])
def test_bad_params_file_stops_the_node_with_the_name_and_value(tmp_path, old, new, words):
    f = tmp_path / "ctrl.yaml"
    assert old in CTRL
    f.write_text(CTRL.replace(old, new))
    p = start_controller(f, new_domain_id())
    code = wait_exit(p, 60)
    out, err = p.communicate()
    assert code == 2, out + err
    for w in words:
        assert w in err, err
    assert "Traceback" not in err


def test_sim_node_refuses_an_unknown_key(tmp_path):
    f = tmp_path / "sim.yaml"
    f.write_text((CONFIG / "sim_flight.yaml").read_text().replace("seed: 1", "seed: 1\n      sede: 2"))
    p = subprocess.Popen([executable("quad_sim"), "--ros-args", "--params-file", str(CONFIG / "paper_vehicle.yaml"),
                          "--params-file", str(f)], env=ros_env(new_domain_id()), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert wait_exit(p, 60) == 2
    assert "mocap.sede" in p.communicate()[1]


def _value(v):
    if isinstance(v, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    if isinstance(v, list):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=v)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)


def test_runtime_parameter_changes_are_validated_and_atomic():
    domain = new_domain_id()
    p = start_controller(CONFIG / "controller_flight_75hz.yaml", domain)
    probe = Probe(domain)
    try:
        state = probe.sub(String, "/flight_state", LATCHED)
        probe.spin_until(lambda: state, 60, "controller up")

        def set_(name, v):
            req = SetParameters.Request(parameters=[ParamMsg(name=name, value=_value(v))])
            return probe.call(SetParameters, "/sosm_controller/set_parameters", req).results[0]

        def get(name):
            r = probe.call(GetParameters, "/sosm_controller/get_parameters", GetParameters.Request(names=[name]))
            v = r.values[0]
            return v.double_value if v.type == ParameterType.PARAMETER_DOUBLE else list(v.double_array_value)

        r = set_("gains.alpha", -1.0)
        assert not r.successful and "gains.alpha" in r.reason
        r = set_("gains.alpha", 0.0)
        assert not r.successful and "SosmGains.alpha = 0.0: must be > 0" in r.reason
        r = set_("gains.kd_diag", [0.02, 0.02])
        assert not r.successful and "3 elements" in r.reason
        r = set_("supervisor.descend_after_s", 5.0)    # would break level < descend < motors off
        assert not r.successful and "must increase" in r.reason
        r = set_("rigid_body", "other")
        assert not r.successful                        # read-only: topics are fixed at start
        assert get("gains.alpha") == 9.0 and get("gains.kd_diag") == [0.02, 0.02, 0.04]
        r = set_("gains.alpha", 8.0)
        assert r.successful, r.reason
        assert get("gains.alpha") == 8.0
        assert p.poll() is None
    finally:
        probe.close()
        p.terminate()
        p.wait(10)


STALLS = {
    # spin never returns: it swallows the interrupt (Python still runs: the guard's timer names the node).
    # 'spinning' is printed, and the loop jumps back, inside the try: an interrupt raised outside it (the
    # test signals as soon as it reads the line) would end the spin, a clean stop with exit code 0 (how
    # this test failed on a loaded machine)
    "python": ("def spin(n):\n"
               "    while True:\n"
               "        try:\n"
               "            print('spinning', flush=True)\n"
               "            while True:\n"
               "                time.sleep(0.05)\n"
               "        except KeyboardInterrupt:\n"
               "            pass\n"
               "ros_node.run_node(lambda: Node('stuck'), 'stuck', spin=spin)\n",
               ["the stop stalled for 1 s", "in spin"]),
    # the teardown blocks in C with the GIL held (as rclpy's calls into rcl/rmw do): no Python thread runs
    # again, only faulthandler's C watchdog can end it (the realtime sim that outlived SIGINT by 20 s).
    # The Python timer is silenced here: on a loaded host it could fire before hold_gil was reached
    "gil held in C": ("ros_node._StallGuard._fire = lambda self: None\n"
                      "def spin(n):\n"
                      "    try:\n"
                      "        print('spinning', flush=True)\n"
                      "        while True:\n"
                      "            time.sleep(0.05)\n"
                      "    except KeyboardInterrupt:\n"
                      "        pass\n"
                      "def hold_gil(n):\n"
                      "    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})\n"
                      "    ctypes.PyDLL(None).sleep(60)\n"
                      "ros_node.run_node(lambda: Node('stuck'), 'stuck', spin=spin, on_exit=hold_gil)\n",
                      ["Timeout (0:00:02)!", "in hold_gil"]),
}


@pytest.mark.parametrize("stall", list(STALLS))
def test_a_stop_that_stalls_ends_the_process_with_its_stacks(stall):
    """The shared node skeleton: after Ctrl-C, a node whose stop never completes is ended
    TEARDOWN_GRACE_S later (+1 s when only the C watchdog can act), with every thread's stack on stderr
    and exit code 1, instead of living on."""
    import signal
    import sys
    import time
    body, words = STALLS[stall]
    code = ("import ctypes, signal, time\nimport rclpy\nfrom rclpy.node import Node\n"
            "from quad_common import ros_node\nros_node.TEARDOWN_GRACE_S = 1.0\n" + body)
    p = subprocess.Popen([sys.executable, "-c", code], env=ros_env(new_domain_id()), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "spinning"
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()                                       # never leave it behind
        p.communicate()
        pytest.fail("the stalled node was still alive 20 s after SIGINT")
    assert time.monotonic() - t0 > 0.9, err             # not before the grace period
    assert p.returncode == 1, (p.returncode, err)
    for w in words:
        assert w in err, err                            # the stack names where it was
