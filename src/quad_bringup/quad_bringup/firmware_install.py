"""`quadfly firmware install --port PORT`: the stage firmware, its config and the key onto a connected
board (Raspberry Pi Pico with MicroPython >= 1.22), with ``mpremote``. No ROS.

The board's parameters come from a params file (config/pwm_stage.yaml, section ``pwm_stage``),
validated by the firmware's own table, and are written as stage_config.json; the ids are checked
against the bridge's file, so that the pair can talk. ``--dry-run`` prints the mpremote command and
writes the files it would copy, without a board.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import sys
from pathlib import Path

from quad_common.config import ConfigError, from_params
from quad_common.params_file import node_params

SECTION = "pwm_stage"


def load_board_params(paths):
    from quad_sim_node.pwm_stage import BoardStageParams
    return from_params(BoardStageParams, node_params(paths, SECTION), source=f"{paths} [{SECTION}]")


def check_pairing(board, bridge) -> None:
    """The board and the bridge must name each other, and sign (or not) alike."""
    lp = bridge.link
    pairs = [("system_id", board.system_id, "link.target_system", lp.target_system),
             ("component_id", board.component_id, "link.target_component", lp.target_component),
             ("gcs_system_id", board.gcs_system_id, "link.system_id", lp.system_id),
             ("gcs_component_id", board.gcs_component_id, "link.component_id", lp.component_id),
             ("require_signed", board.require_signed, "link.require_signed", lp.require_signed)]
    for a, va, b, vb in pairs:
        if va != vb:
            raise ConfigError(f"{SECTION}.{a} = {va!r} but the bridge's {b} = {vb!r}: the two would not talk")
    tm = bridge.thrust_map
    if (board.pwm_min_us, board.pwm_max_us) != (tm.pwm_min_us, tm.pwm_max_us):
        raise ConfigError(f"{SECTION} pulses [{board.pwm_min_us}, {board.pwm_max_us}] µs differ from the bridge's "
                          f"thrust_map endpoints [{tm.pwm_min_us:g}, {tm.pwm_max_us:g}] µs")


def stage_files(firmware_dir: Path) -> list[Path]:
    return sorted(firmware_dir.glob("*.py"))


def prepare(staging: Path, board, key_file: Path | None) -> list[tuple[Path, str]]:
    """(local file, name on the board) for everything to copy: firmware, stage_config.json, stage.key, and
    main.py last, so that a board unplugged halfway never boots a half-installed stage."""
    from quad_bridge.mavlink_link import read_key_file
    from quad_sim_node.pwm_stage import FIRMWARE_DIR
    staging.mkdir(parents=True, exist_ok=True)
    files = [(f, f.name) for f in stage_files(FIRMWARE_DIR) if f.name != "main.py"]
    cfg = staging / "stage_config.json"
    cfg.write_text(json.dumps(dataclasses.asdict(board), indent=1) + "\n")
    files.append((cfg, "stage_config.json"))
    if board.require_signed and key_file is None:
        raise ConfigError(f"{SECTION}.require_signed is true: give --key FILE (the bridge's link.key_file)")
    if key_file is not None:
        key = read_key_file(key_file)                  # mode 600, 32 bytes
        k = staging / "stage.key"
        k.touch(mode=0o600)
        k.write_text(key.hex() + "\n")
        files.append((k, "stage.key"))
    return files + [(FIRMWARE_DIR / "main.py", "main.py")]


def mpremote_argv(mpremote: str, port: str, files) -> list[str]:
    """One mpremote call: connect, copy each file to the board's root, then reset (main.py starts)."""
    argv = [mpremote, "connect", port]
    for local, name in files:
        argv += ["fs", "cp", str(local), f":{name}", "+"]
    return argv + ["reset"]


def find_mpremote() -> str:
    here = Path(sys.executable).parent / "mpremote"
    return str(here) if here.exists() else (shutil.which("mpremote") or "mpremote")
