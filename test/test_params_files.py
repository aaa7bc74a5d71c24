"""Every params file in config/ reads, and its sections build the cores' parameter sets."""
import pytest

from quad_bringup import config as cfg
from quad_common.config import ConfigError
from quad_common.params_file import node_params, read_params_file


def test_all_config_files_are_params_files(config_dir):
    files = sorted(config_dir.glob("*.yaml"))
    assert files
    for f in files:
        assert read_params_file(f)


def test_paper_files_build_the_cores(config_dir):
    sim = cfg.load_plant(config_dir / "paper_vehicle.yaml")
    assert sim.vehicle.mass_kg == 0.422 and sim.vehicle.inertia_flu_kgm2[8] == 4.068e-3
    g = cfg.load_gains(config_dir / "paper_gains_1khz.yaml")
    assert g.kd_diag == (2.0, 2.0, 2.0) and g.gamma_diag == (0.001,) * 3 and g.sigma_max == 1.0e6
    sc = cfg.load_scenarios(config_dir / "paper_scenarios.yaml")
    assert sc.loop.loop_count == 4 and sc.regulation.target_enu_m == (0.1, 0.1, 0.5)


def test_wildcard_section_is_overlaid_by_the_node_section(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    a: 1\n    b: 2\n/ns/quad_sim:\n  ros__parameters:\n    b: 3\n    c: {d: 1e-3}\n")
    assert node_params(f, "quad_sim") == {"a": 1, "b": 3, "c.d": 0.001}


def test_unknown_key_in_a_section_is_an_error(tmp_path, config_dir):
    f = tmp_path / "sim.yaml"
    f.write_text((config_dir / "paper_vehicle.yaml").read_text().replace("mass_kg:", "mas_kg:"))
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\): vehicle.mas_kg; missing parameter\(s\): vehicle.mass_kg"):
        cfg.load_plant(f)


@pytest.mark.parametrize("text,words", [
    ("quad_sim: [1, 2]\n", "no 'ros__parameters'"),
    ("quad_sim:\n  ros__parameters: {a: 1}\n  extra: 1\n", "unknown key"),
    ("quad_simm:\n  ros__parameters: {a: 1}\n", "addressed to no node"),
    ("quad_sim:\n  ros__parameters: 42\n", "must be a mapping"),
    ("quad_sim:\n  ros__parameters:\n    a: 1\n    a: 2\n", "given twice"),
    ("quad_sim:\n  ros__parameters:\n    a: [1, 2.0]\n", "mixes float, int"),
    ("quad_sim:\n  ros__parameters:\n    a: [[1.0], [2.0]]\n", "nested lists"),
    ("quad_sim:\n  ros__parameters:\n    a: []\n", "empty list"),
    ("quad_sim:\n  ros__parameters:\n    a:\n", "no value"),
    ("42\n", "mapping of node names"),
    ("- a\n", "mapping of node names"),
    ("a: [\n", "not valid YAML"),
])
def test_malformed_params_files_name_the_file(tmp_path, text, words):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        read_params_file(f)
    assert str(f) in str(e.value) and words in str(e.value)


def test_every_numeric_parameter_of_every_parameter_set_has_a_physical_range():
    """A 1e308 kg mass used to start the node: every number gets a lower and an upper bound."""
    import dataclasses
    import importlib
    import inspect
    import pkgutil
    import typing

    from quad_common.config import Validated
    missing, n = [], 0
    for pkg in ("quad_common", "quad_sosm_control", "quad_sim_node", "quad_bridge", "quad_bringup", "quad_flight_data"):
        for info in pkgutil.iter_modules(importlib.import_module(pkg).__path__):
            if info.name.endswith("_node") or info.name in ("ros_node", "setup"):
                continue
            mod = importlib.import_module(f"{pkg}.{info.name}")
            for cls in vars(mod).values():
                if not (inspect.isclass(cls) and issubclass(cls, Validated) and dataclasses.is_dataclass(cls)):
                    continue
                hints = typing.get_type_hints(cls)
                for f in dataclasses.fields(cls):
                    h = hints[f.name]
                    if h in (int, float) or typing.get_origin(h) is tuple:
                        n += 1
                        if f.metadata.get("lo") is None or f.metadata.get("hi") is None:
                            missing.append(f"{cls.__name__}.{f.name}")
    assert n > 150 and not missing, missing
