"""The workspace builds with colcon as ament_python packages, and the installed executables run from
install/<pkg>/lib/<pkg>/ with --ros-args --params-file, as `ros2 run` starts them."""
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from helpers import CONFIG, ROOT
from ros_helpers import BEST_EFFORT, LATCHED, Probe, new_domain_id, ros_env

pytestmark = pytest.mark.timeout(300)
PACKAGES = ("quad_common", "quad_sosm_control", "quad_sim_node", "quad_bridge", "quad_bringup")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(ROOT / "src", ws / "src", ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
    shutil.copytree(ROOT / "firmware", ws / "firmware", ignore=shutil.ignore_patterns("__pycache__"))
    colcon = Path(sys.executable).parent / "colcon"
    r = subprocess.run([str(colcon), "build", "--event-handlers", "console_direct-"], cwd=ws,
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    return ws


def test_every_package_is_installed_with_its_ament_index_marker(workspace):
    for pkg in PACKAGES:
        assert (workspace / "install" / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).exists()
        assert (workspace / "install" / pkg / "share" / pkg / "package.xml").exists()
    for launch in ("sim_flight.launch.py", "controller.launch.py"):
        assert (workspace / "install" / "quad_bringup" / "share" / "quad_bringup" / "launch" / launch).exists()
    assert (workspace / "install" / "quad_sim_node" / "share" / "quad_sim_node" / "firmware" / "pwm_stage" /
            "stage_core.py").exists()                      # the stage firmware the simulator runs
    for pkg, exe in (("quad_sim_node", "quad_sim"), ("quad_sosm_control", "sosm_controller"),
                     ("quad_bringup", "quadfly")):
        assert os.access(workspace / "install" / pkg / "lib" / pkg / exe, os.X_OK), exe


def test_installed_executables_come_up_with_params_files(workspace):
    """Sourcing install/setup.bash puts the installed packages first on PYTHONPATH; the nodes are then
    started from lib/<pkg>/ like `ros2 run quad_sim_node quad_sim --ros-args --params-file ...`."""
    domain = new_domain_id()
    inst = workspace / "install"
    sim = (f"source {inst}/setup.bash && exec {inst}/quad_sim_node/lib/quad_sim_node/quad_sim --ros-args "
           f"--params-file {CONFIG}/paper_vehicle.yaml --params-file {CONFIG}/sim_flight.yaml -p mode:=realtime")
    ctl = (f"source {inst}/setup.bash && exec {inst}/quad_sosm_control/lib/quad_sosm_control/sosm_controller "
           f"--ros-args --params-file {CONFIG}/controller_flight_75hz.yaml")
    env = ros_env(domain)
    procs = [subprocess.Popen(["bash", "-c", c], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for c in (sim, ctl)]
    probe = Probe(domain)
    try:
        poses = probe.sub(PoseStamped, "/vrpn_mocap/quad/pose", BEST_EFFORT)
        state = probe.sub(String, "/flight_state", LATCHED)
        probe.spin_until(lambda: len(poses) > 20 and state, 60, "sim poses and controller state")
        assert state[-1].data == "DISARMED"
        assert poses[-1].header.frame_id == "world"
        assert all(p.poll() is None for p in procs)
    finally:
        probe.close()
        for p in procs:
            p.send_signal(signal.SIGINT)        # what ros2 run / ros2 launch send on Ctrl-C
        for p in procs:
            try:
                out = p.communicate(timeout=20)[0]
            except subprocess.TimeoutExpired:
                p.kill()
                out = p.communicate()[0]
                pytest.fail(f"did not stop within 20 s of SIGINT: {out}")
            assert "Traceback" not in out, out
    # The installed code ran, not the source tree's: the module path says so.
    r = subprocess.run(["bash", "-c", f"source {inst}/setup.bash && {sys.executable} -c "
                        "'import quad_sim_node; print(quad_sim_node.__file__)'"], capture_output=True, text=True)
    assert str(inst) in r.stdout, r.stdout + r.stderr


def test_launch_files_name_real_executables_and_params_files():
    """`launch` is not on PyPI, so the launch files cannot run here; check what they refer to instead."""
    import ast
    import re
    entry_points = {}
    for pkg in PACKAGES:
        for m in re.finditer(r"'(\w+) = ", (ROOT / "src" / pkg / "setup.py").read_text()):
            entry_points.setdefault(pkg, set()).add(m.group(1))
    for f in (ROOT / "src" / "quad_bringup" / "launch").glob("*.launch.py"):
        tree = ast.parse(f.read_text())
        nodes = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, "id", "") == "Node"]
        assert nodes, f
        for n in nodes:
            kw = {k.arg: k.value.value for k in n.keywords if isinstance(k.value, ast.Constant)}
            assert kw["executable"] in entry_points[kw["package"]], (f, kw)
        for s in re.findall(r'"(\w+\.yaml)"', f.read_text()):
            assert (CONFIG / s).exists(), (f, s)
