import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


@pytest.fixture(scope="session")
def config_dir() -> pathlib.Path:
    return CONFIG

# Every ROS participant of the tests, in this process and in the nodes it starts, discovers on this
# host only (each test also has its own ROS_DOMAIN_ID, see ros_helpers.new_domain_id).
import os  # noqa: E402

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture(autouse=True)
def _release_domain_leases():
    """The ROS domains a test leased (ros_helpers.new_domain_id) go back to the pool when it ends."""
    yield
    import ros_helpers
    while ros_helpers.LEASES:
        ros_helpers.LEASES.pop().release()
