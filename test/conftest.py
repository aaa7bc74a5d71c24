import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


@pytest.fixture(scope="session")
def config_dir() -> pathlib.Path:
    return CONFIG
