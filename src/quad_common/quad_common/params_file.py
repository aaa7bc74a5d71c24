"""Reading ROS 2 params files (``--params-file`` YAML) without ROS, for the offline tools.

The format is the one ``rcl_yaml_param_parser`` reads::

    /**:                      # wildcard: every node
      ros__parameters: {...}
    sosm_controller:          # one node (a leading '/' and a namespace are allowed)
      ros__parameters:
        gains:
          kd_diag: [2.0, 2.0, 2.0]   # nested dicts become dotted names: gains.kd_diag

A node's parameters are the wildcard section overlaid by its own section, as in ROS.

This reader is the one path from a params file to a parameter set: the offline tools (``quadfly``)
use it, and every node runs it on the files given with ``--params-file`` before ``rclpy.init``
(``ros_node.run_node``), so a file gets the same verdict from both, in one line naming the file. It
refuses what ``rcl_yaml_param_parser`` refuses (a ``ros__parameters`` that is not a mapping, lists
of mixed types, nested lists, empty lists, empty values), and also what ROS would silently accept:
a key given twice (YAML keeps the last) and a section addressed to no node of the suite (a misspelt
node name: ROS ignores it, and the node runs without those values).
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import re

import yaml

from .config import ConfigError

# The sections a params file of the suite may hold: its nodes and its offline tools' sections.
SUITE_SECTIONS = frozenset({
    "quad_sim", "sosm_controller", "quad_bridge", "quad_recorder", "quad_player",       # the nodes
    "pwm_stage",                                                                         # the stage firmware
    "quadfly_mission", "quadfly_paper", "quadfly_bench_control", "lee_se3", "cascaded_pid", "lee_se3_pred",
    "cascaded_pid_pred",                                                                 # bench: with the predictor
    "quadfly_calibrate", "quadfly_motor_test", "quadfly_gains_certify", "quadfly_link_probe", "quadfly_teleop",
    "quadfly_flight"})


class _Loader(yaml.SafeLoader):
    """YAML 1.1 loader that also reads YAML 1.2 floats (``1e-3``, ``1.0e6``) as numbers, as ROS's
    params-file parser does; PyYAML alone would read them as strings."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)
                |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def _mapping_no_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen = {}
    for k, _ in node.value:
        key = loader.construct_object(k, deep=True)
        if key in seen:
            raise ConfigError(f"line {k.start_mark.line + 1}: key {key!r} given twice (first on line "
                              f"{seen[key] + 1}); YAML would keep the last one silently")
        seen[key] = k.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_no_duplicates)


def _check_value(key: str, v: Any) -> None:
    """What rcl_yaml_param_parser can type: a scalar, or a non-empty list of scalars of one type."""
    if v is None:
        raise ConfigError(f"{key}: no value")
    if isinstance(v, list):
        if not v:
            raise ConfigError(f"{key}: an empty list has no type (ROS cannot declare it)")
        kinds = set()
        for x in v:
            if isinstance(x, (list, Mapping)):
                raise ConfigError(f"{key}: nested lists and mappings in a list are not parameters")
            if x is None:
                raise ConfigError(f"{key}: a list with an empty element")
            kinds.add(bool if isinstance(x, bool) else type(x))
        if len(kinds) > 1:
            raise ConfigError(f"{key}: a list mixes {', '.join(sorted(k.__name__ for k in kinds))} "
                              "(ROS needs one type; write 1.0 for a float)")
    elif not isinstance(v, (bool, int, float, str)):
        raise ConfigError(f"{key}: a {type(v).__name__} is not a parameter value")


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts to dotted names, as ROS does for parameters; values checked as rcl would type them."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if not isinstance(k, str):
            raise ConfigError(f"{prefix}{k!r}: a parameter name must be a string")
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            if not v:
                raise ConfigError(f"{key}: an empty mapping")
            out.update(flatten(v, key + "."))
        else:
            _check_value(key, v)
            out[key] = v
    return out


def section_node(section: str) -> str:
    """The node a section is addressed to: ``/ns/node`` and ``node`` -> ``node``; ``/**`` stays."""
    return section if section == "/**" else section.lstrip("/").split("/")[-1]


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{node name: flat parameters}`` of a params file; the wildcard section is under ``/**``."""
    path = Path(path)
    try:
        doc = yaml.load(path.read_text(), Loader=_Loader)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read params file: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {' '.join(str(e).split())}") from None
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{path}: a params file is a mapping of node names, got {type(doc).__name__}")
    out: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ConfigError(f"{path}: section {node!r} has no 'ros__parameters'")
        extra = set(body) - {"ros__parameters"}
        if extra:
            raise ConfigError(f"{path}: section {node!r} has unknown key(s) {sorted(extra)}")
        name = section_node(str(node))
        if name != "/**" and name not in SUITE_SECTIONS:
            raise ConfigError(f"{path}: section {node!r} is addressed to no node of the suite "
                              f"(known: {', '.join(sorted(SUITE_SECTIONS))}); a misspelt node name is ignored by ROS")
        params = body["ros__parameters"]
        if not isinstance(params, Mapping):
            raise ConfigError(f"{path}: section {node!r}: ros__parameters must be a mapping of names to values, "
                              f"got {type(params).__name__}")
        if name in out:
            raise ConfigError(f"{path}: node {name!r} has two sections")
        try:
            out[name] = flatten(params)
        except ConfigError as e:
            raise ConfigError(f"{path}: section {node!r}: {e}") from None
    return out


def parse_value(where: str, text: str) -> Any:
    """A ``-p name:=value`` value, typed as ROS types it (YAML, 1.2 floats)."""
    try:
        v = yaml.load(text, Loader=_Loader) if text.strip() else ""
    except (yaml.YAMLError, ConfigError) as e:
        raise ConfigError(f"{where}: not a value: {' '.join(str(e).split())}") from None
    _check_value(where, v)
    return v


def node_params(paths: str | Path | list[str | Path], node_name: str) -> dict[str, Any]:
    """The flat parameters ``node_name`` gets from one or more params files (later files win)."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    merged: dict[str, Any] = {}
    for p in paths:
        sections = read_params_file(p)
        merged.update(sections.get("/**", {}))
        merged.update(sections.get(node_name, {}))
    return merged
