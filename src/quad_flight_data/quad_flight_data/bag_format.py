"""The rosbag2 (Jazzy, metadata version 9) on-disk format, in one place: type definitions and hashes
from the rosbags Jazzy type store, offered-QoS serialisation, ``metadata.yaml``, file names.

A bag is a directory ``NAME/`` holding ``metadata.yaml`` and the storage files ``NAME_0.mcap``,
``NAME_1.mcap``, ... (or ``.db3``), which is what ``ros2 bag record`` writes and what ``ros2 bag
info/play``, Foxglove and PlotJuggler open.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_typestore
import yaml

METADATA_VERSION = 9          # rosbag2 Jazzy
ROS_DISTRO = "jazzy"
STORAGES = {"mcap": ".mcap", "sqlite3": ".db3"}
COMPRESSIONS = ("none", "zstd", "lz4")     # MCAP chunk compression; sqlite3 stores messages as they come

_TYPESTORE = None


class BagError(Exception):
    """A bag that cannot be read or written as asked; the message names the file (and topic)."""


def typestore():
    """The Jazzy type store (built once: ~50 ms)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


@dataclass(frozen=True)
class TypeInfo:
    msgtype: str          # e.g. geometry_msgs/msg/PoseStamped
    msgdef: str           # ros2msg text with its dependencies, as rosbag2 stores it
    rihs01: str           # type description hash (REP 2011)


def type_info(msgtype: str) -> TypeInfo:
    """Definition and hash of a type of the Jazzy store; BagError for a type it does not know."""
    ts = typestore()
    if msgtype not in ts.fielddefs:
        raise BagError(f"message type {msgtype!r} is not in the ROS 2 Jazzy type store")
    msgdef, _ = ts.generate_msgdef(msgtype, ros_version=2)
    return TypeInfo(msgtype, msgdef, ts.hash_rihs01(msgtype))


INFINITE_NS = 2**63 - 1          # RMW_DURATION_INFINITE


def rmw_time(ns: int) -> QosTime:
    """A duration as rmw_time_t {sec, nsec}: infinite is {9223372036, 854775807}."""
    return QosTime(*divmod(int(ns), 10**9))


def qos(reliable: bool, transient_local: bool, *, history: str = "unknown", depth: int = 0,
        deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS, liveliness: str = "automatic",
        lease_ns: int = INFINITE_NS) -> Qos:
    """One offered QoS profile as Jazzy's rosbag2 records it: the publisher's profile as the graph reports
    it (rosbag2_storage/qos.cpp serialises rclcpp's TopicEndpointInfo as is). Discovery does not carry
    history and depth, so the graph reports ``unknown`` and 0; deadline, lifespan and liveliness lease
    come as offered, the usual infinite ones as {sec: 9223372036, nsec: 854775807}; liveliness
    ``automatic``. The defaults are that report for a publisher with the default durations."""
    return Qos(QosHistory[history.upper()], depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               rmw_time(deadline_ns), rmw_time(lifespan_ns), QosLiveliness[liveliness.upper()], rmw_time(lease_ns),
               False)


def qos_yaml(profiles: list[Qos]) -> str:
    """The string form stored per topic in MCAP channel metadata and the sqlite3 topics table."""
    return _dump(dump_qos_v9(profiles)).strip()


def qos_from_yaml(text: str | list) -> list[Qos]:
    if not text:
        return []
    if isinstance(text, str):
        text = yaml.safe_load(text) or []
    return parse_qos(text)


def _dump(obj) -> str:
    # PyYAML's C dumper: ruamel (what rosbags uses) takes ~0.1 s per metadata file
    return yaml.dump(obj, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper), default_flow_style=False,
                     sort_keys=False)


@dataclass
class TopicRecord:
    name: str
    info: TypeInfo
    qos: list[Qos]
    count: int = 0


@dataclass
class FileRecord:
    path: str                 # relative to the bag directory
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0

    def add(self, t_ns: int) -> None:
        self.start_ns = min(self.start_ns, t_ns)
        self.end_ns = max(self.end_ns, t_ns)
        self.count += 1


@dataclass
class BagInfo:
    storage: str
    topics: list[TopicRecord] = field(default_factory=list)
    files: list[FileRecord] = field(default_factory=list)
    compression: str = "none"
    custom_data: dict[str, str] = field(default_factory=dict)

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping of metadata.yaml (version 9)."""
        files = [f for f in self.files if f.count] or self.files[:1]
        start = min((f.start_ns for f in files if f.count), default=0)
        end = max((f.end_ns for f in files if f.count), default=0)
        return {
            "version": METADATA_VERSION,
            "storage_identifier": self.storage,
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(t.count for t in self.topics),
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.info.msgtype, "serialization_format": "cdr",
                                    "offered_qos_profiles": dump_qos_v9(t.qos),
                                    "type_description_hash": t.info.rihs01},
                 "message_count": t.count} for t in self.topics],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path for f in files],
            "files": [{"path": f.path,
                       "starting_time": {"nanoseconds_since_epoch": f.start_ns if f.count else 0},
                       "duration": {"nanoseconds": max(0, f.end_ns - f.start_ns) if f.count else 0},
                       "message_count": f.count} for f in files],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }

    def metadata_yaml(self) -> str:
        return _dump({"rosbag2_bagfile_information": self.metadata()})

    def inner_metadata_yaml(self) -> str:
        """What rosbag2 puts in the MCAP ``rosbag2`` metadata record and the sqlite3 metadata table."""
        return _dump(self.metadata()).strip()


def write_metadata(bag_dir: Path, info: BagInfo) -> Path:
    """Atomically (write + rename), so that a crash never leaves half a metadata.yaml."""
    path = bag_dir / "metadata.yaml"
    tmp = bag_dir / "metadata.yaml.tmp"
    tmp.write_text(info.metadata_yaml(), "utf8")
    tmp.replace(path)
    return path


def storage_file(bag_dir: Path, index: int, storage: str) -> Path:
    return bag_dir / f"{bag_dir.name}_{index}{STORAGES[storage]}"
