"""Reading ROS 2 params files (``--params-file`` YAML) without ROS, for the offline tools.

The format is the one ``rcl_yaml_param_parser`` reads::

    /**:                      # wildcard: every node
      ros__parameters: {...}
    sosm_controller:          # one node (a leading '/' and a namespace are allowed)
      ros__parameters:
        gains:
          kd_diag: [2.0, 2.0, 2.0]   # nested dicts become dotted names: gains.kd_diag

A node's parameters are the wildcard section overlaid by its own section, as in ROS.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import re

import yaml

from .config import ConfigError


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


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts to dotted names, as ROS does for parameters."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{node name: flat parameters}`` of a params file; the wildcard section is under ``/**``."""
    path = Path(path)
    try:
        doc = yaml.load(path.read_text(), Loader=_Loader)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read params file: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{path}: a params file is a mapping of node names, got {type(doc).__name__}")
    out: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ConfigError(f"{path}: section {node!r} has no 'ros__parameters'")
        extra = set(body) - {"ros__parameters"}
        if extra:
            raise ConfigError(f"{path}: section {node!r} has unknown key(s) {sorted(extra)}")
        name = str(node) if str(node) == "/**" else str(node).lstrip("/").split("/")[-1]
        out[name] = flatten(body["ros__parameters"] or {})
    return out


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
