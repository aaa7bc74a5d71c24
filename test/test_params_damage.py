"""Damaged params files: one verdict from the offline tools (quadfly) and from the nodes, never a silent
acceptance of what cannot be meant, never a traceback.

Every shipped file is damaged a few dozen ways (seeded: values replaced by 1e308, strings, mixed, nested
or empty lists, empty values, ints for floats and floats for ints, keys duplicated, deleted or misspelt,
the node name misspelt, ros__parameters a scalar, invalid YAML). For each variant: the verdict of the
quadfly loader, the verdict of the node's own check (``ros_node.check_args``, what ``run_node`` runs
before ``rclpy.init``), and, when both accept, the real ROS path (rcl's params parser in ``rclpy.init``
and the node's declared parameters, ``NodeParams``) must accept too.
"""
from __future__ import annotations

import random
import re
import subprocess

import pytest
import rclpy
from rclpy.node import Node

from helpers import CONFIG
from quad_bringup import config as cfg
from quad_bridge.bridge import BridgeParams
from quad_common.config import ConfigError, from_params
from quad_common.params_file import node_params
from quad_common.ros_node import NodeParams, check_args
from quad_flight_data.player import PlayerParams
from quad_flight_data.recorder import RecorderParams
from quad_bringup.processes import executable
from quad_sim_node.simulator import SimNodeParams
from quad_sosm_control.flight_core import ControllerParams

SIM = [CONFIG / "paper_vehicle.yaml", CONFIG / "sim_flight.yaml"]
# file -> (node, parameter set or None for an offline-only section, the files it is used with, the loader)
FILES = {
    "paper_vehicle.yaml": ("quad_sim", SimNodeParams, lambda f: [f, SIM[1]], cfg.load_sim_node),
    "sim_flight.yaml": ("quad_sim", SimNodeParams, lambda f: [SIM[0], f], cfg.load_sim_node),
    "sim_hil.yaml": ("quad_sim", SimNodeParams, lambda f: SIM + [f], cfg.load_sim_node),
    "controller_flight_75hz.yaml": ("sosm_controller", ControllerParams, lambda f: [f], cfg.load_controller),
    "controller_tracking_75hz.yaml": ("sosm_controller", ControllerParams, lambda f: [f], cfg.load_controller),
    "controller_tracking_1khz.yaml": ("sosm_controller", ControllerParams, lambda f: [f], cfg.load_controller),
    "bridge.yaml": ("quad_bridge", BridgeParams, lambda f: [f], cfg.load_bridge),
    "recorder.yaml": ("quad_recorder", RecorderParams, lambda f: [f],
                      lambda fs: from_params(RecorderParams, node_params(fs, "quad_recorder"), source=str(fs))),
    "player.yaml": ("quad_player", PlayerParams, lambda f: [f],
                    lambda fs: from_params(PlayerParams, {**node_params(fs, "quad_player"), "bag_path": "b"},
                                           source=str(fs))),
    "mission.yaml": ("quadfly_mission", None, lambda f: [f], cfg.load_mission),
    "paper_scenarios.yaml": ("quadfly_paper", None, lambda f: [f], cfg.load_scenarios),
    "paper_gains_1khz.yaml": ("sosm_controller", None, lambda f: [f], cfg.load_gains),
}
VARIANTS_PER_FILE = 30
VALUE_LINE = re.compile(r"^(\s+)([A-Za-z_][A-Za-z0-9_]*): (\S.*?)(\s+#.*)?$")
SILENT_BEFORE = ("1e308", "-1e308", "dup", "scalar_params", "node_name", "overlay_42", "mixed", "nested", "empty")


def damage(text: str, rng: random.Random) -> tuple[str, str]:
    lines = text.split("\n")
    vals = [i for i, l in enumerate(lines) if VALUE_LINE.match(l) and "ros__parameters" not in l]
    kind = rng.choice(["1e308", "-1e308", "string", "mixed", "nested", "empty", "novalue", "bool", "int_for_float",
                       "float_for_int", "dup", "delete", "misspell", "node_name", "scalar_params", "overlay_42",
                       "yaml", "tiny"])
    if kind == "node_name":
        i = next(i for i, l in enumerate(lines) if re.match(r"^[A-Za-z/]", l))
        lines[i] = lines[i].replace(":", "x:", 1)
        return "\n".join(lines), kind
    if kind == "scalar_params":
        i = next(i for i, l in enumerate(lines) if "ros__parameters:" in l)
        return "\n".join(lines[:i + 1]).replace("ros__parameters:", "ros__parameters: 42"), kind
    if kind == "overlay_42":
        return "42\n", kind
    if kind == "yaml":
        lines.insert(rng.randrange(len(lines)), "  a: [")
        return "\n".join(lines), kind
    i = rng.choice(vals)
    ind, key, val, _ = VALUE_LINE.match(lines[i]).groups()
    new = {"1e308": "1.0e308", "-1e308": "-1.0e308", "string": "fast", "mixed": "[1.0, 2]", "nested": "[[1.0], [2.0]]",
           "empty": "[]", "novalue": "", "bool": "true", "tiny": "1.0e-300"}.get(kind)
    if kind == "int_for_float":
        new = re.sub(r"(\d+)\.0\b", r"\1", val)
    elif kind == "float_for_int":
        new = re.sub(r"^(\d+)$", r"\1.5", val)
    if kind == "dup":
        lines.insert(i + 1, lines[i])
    elif kind == "delete":
        del lines[i]
    elif kind == "misspell":
        lines[i] = f"{ind}{key}x: {val}"
    else:
        lines[i] = f"{ind}{key}: {new}".rstrip() if new else f"{ind}{key}:"
    return "\n".join(lines), kind


def verdict(fn) -> str | None:
    """None when accepted, else the one-line error."""
    try:
        fn()
        return None
    except ConfigError as e:
        msg = str(e)
        assert "\n" not in msg and "Traceback" not in msg, msg
        return msg


def ros_accepts(node: str, cls, files) -> str | None:
    """What the real ROS path says: rcl's params parser (rclpy.init) and the node's declared parameters."""
    ctx = rclpy.Context()
    args = ["x", "--ros-args"] + [a for f in files for a in ("--params-file", str(f))]
    if cls is PlayerParams:
        args += ["-p", "bag_path:=b"]
    try:
        rclpy.init(context=ctx, args=args)
    except Exception as e:
        return f"rclpy.init: {e}"
    n = None
    try:
        n = Node(node, context=ctx)
        NodeParams(n, cls)
        return None
    except Exception as e:
        return f"{type(e).__name__}: {e}"
    finally:
        if n is not None:
            n.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("name", sorted(FILES))
def test_damaged_files_get_one_verdict_from_quadfly_and_the_node(tmp_path, name):
    node, cls, use_with, load = FILES[name]
    text = (CONFIG / name).read_text()
    rng = random.Random(name)
    refused = 0
    for k in range(VARIANTS_PER_FILE):
        bad, kind = damage(text, rng)
        f = tmp_path / f"{k}_{name}"
        f.write_text(bad)
        files = use_with(f)
        offline = verdict(lambda: load(files))
        if kind in SILENT_BEFORE:
            assert offline is not None, (name, kind, "accepted silently")
        if cls is None:
            continue
        argv = ["x", "--ros-args"] + [a for p in files for a in ("--params-file", str(p))] + \
            (["-p", "bag_path:=b"] if cls is PlayerParams else [])
        nodev = verdict(lambda: check_args(cls, node, argv))
        assert (offline is None) == (nodev is None), (name, kind, offline, nodev)
        if nodev is None:
            ros = ros_accepts(node, cls, files)
            assert ros is None, (name, kind, ros)
        else:
            refused += 1
    assert cls is None or refused > 0


@pytest.mark.timeout(120)
def test_the_real_node_refuses_in_one_line_and_helps(tmp_path):
    """The executables themselves: what rcl's parser would have refused with a traceback (a mixed list,
    a scalar ros__parameters) is one line naming the file and exit 2; --help lists the parameters, exit 0."""
    exe = executable("sosm_controller")
    text = (CONFIG / "controller_flight_75hz.yaml").read_text()
    for bad, words in ((text.replace("kd_diag: [0.02, 0.02, 0.04]", "kd_diag: [0.02, 2, 0.04]"), "mixes float, int"),
                       (text.replace("kd_diag: [0.02, 0.02, 0.04]", "kd_diag: []"), "empty list"),
                       ("sosm_controller:\n  ros__parameters: 42\n", "must be a mapping"),
                       (text.replace("alpha: 9.0", "alpha: 9.0\n      alpha: 8.0"), "given twice")):
        f = tmp_path / "c.yaml"
        f.write_text(bad)
        p = subprocess.run([exe, "--ros-args", "--params-file", str(f)], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and words in p.stderr and str(f) in p.stderr, p.stderr
        assert "Traceback" not in p.stderr and len(p.stderr.strip().split("\n")) == 1, p.stderr
    p = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "input.max_stamp_offset_s  (float [s], (0.0, 3600.0])" in p.stdout, p.stdout[:500]
