"""rosbag2 writer with splitting and a bounded crash-loss window. No ROS imports: the recorder node
hands it serialized (CDR) messages as they come off the wire, and salvage uses it to rewrite bags.

Storage:
* ``mcap`` (Jazzy's default), written with the ``mcap`` library in rosbag2's layout (profile
  ``ros2``, ``ros2msg`` schemas, ``cdr`` channels with ``offered_qos_profiles`` and
  ``topic_type_hash`` metadata, a ``rosbag2`` metadata record at the end). Messages sit in an open
  chunk in memory until it is flushed; :meth:`BagWriter.poll` flushes every ``flush_period_s``, which
  bounds what a ``kill -9`` can lose to that period plus the messages of the current callback.
  A killed recorder leaves a file without summary and footer: ``salvage`` reads it up to the last
  complete chunk.
* ``sqlite3`` in WAL mode with autocommit (every message its own transaction, ``synchronous=NORMAL``):
  a killed process loses nothing that ``write`` returned from; a power loss can lose the last
  transactions unless ``fsync`` is set (``synchronous=FULL``).

Splitting: a new storage file when the messages written to the current one reach ``split_max_bytes``
(serialized bytes, the storage's own overhead aside) or span
``split_max_duration_s`` of log time (0: never). ``metadata.yaml`` is rewritten at every split and
at close, atomically.
"""
from __future__ import annotations

import os
import sqlite3
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer as McapWriter

from .bag_format import (COMPRESSIONS, STORAGES, BagError, BagInfo, FileRecord, TopicRecord, qos_yaml, storage_file,
                         type_info, write_metadata)

_SQLITE_SCHEMA = """
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                    serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
                    type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, encoding TEXT NOT NULL,
                                 encoded_message_definition TEXT NOT NULL, type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL,
                      data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
INSERT INTO schema(schema_version, ros_distro) VALUES (4, 'jazzy');
"""


class _McapFile:
    def __init__(self, path: Path, compression: str, chunk_bytes: int):
        self.path = path
        self._f = open(path, "xb")
        comp = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[compression]
        self._w = McapWriter(self._f, chunk_size=chunk_bytes, compression=comp)
        self._w.start(profile="ros2", library="quad_flight_data")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}          # topic index -> channel id
        self._seq: dict[int, int] = {}

    def add_topic(self, index: int, t: TopicRecord) -> None:
        sid = self._schemas.get(t.info.msgtype)
        if sid is None:
            sid = self._w.register_schema(t.info.msgtype, "ros2msg", t.info.msgdef.encode())
            self._schemas[t.info.msgtype] = sid
        self._channels[index] = self._w.register_channel(
            t.name, "cdr", sid, {"offered_qos_profiles": qos_yaml(t.qos), "topic_type_hash": t.info.rihs01})
        self._seq[index] = 0

    def write(self, index: int, t_ns: int, data: bytes) -> None:
        self._seq[index] += 1
        self._w.add_message(self._channels[index], t_ns, data, t_ns, sequence=self._seq[index])

    def flush(self, fsync: bool) -> None:
        self._w.flush()
        if fsync:
            os.fsync(self._f.fileno())

    def close(self, info: BagInfo) -> None:
        self._w.add_metadata("rosbag2", {"serialized_metadata": info.inner_metadata_yaml()})
        self._w.finish()
        self._f.close()


class _SqliteFile:
    def __init__(self, path: Path, fsync: bool):
        self.path = path
        if path.exists():
            raise BagError(f"{path} exists already")
        # isolation_level=None: autocommit, one transaction per statement.
        self._db = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(f"PRAGMA synchronous={'FULL' if fsync else 'NORMAL'}")
        self._db.executescript(_SQLITE_SCHEMA)
        self._types: set[str] = set()
        self._ids: dict[int, int] = {}

    def add_topic(self, index: int, t: TopicRecord) -> None:
        if t.info.msgtype not in self._types:
            self._db.execute("INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition,"
                             " type_description_hash) VALUES (?, ?, ?, ?)",
                             (t.info.msgtype, "ros2msg", t.info.msgdef, t.info.rihs01))
            self._types.add(t.info.msgtype)
        cur = self._db.execute("INSERT INTO topics (name, type, serialization_format, offered_qos_profiles,"
                               " type_description_hash) VALUES (?, ?, 'cdr', ?, ?)",
                               (t.name, t.info.msgtype, qos_yaml(t.qos), t.info.rihs01))
        self._ids[index] = cur.lastrowid

    def write(self, index: int, t_ns: int, data: bytes) -> None:
        self._db.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
                         (self._ids[index], t_ns, data))

    def flush(self, fsync: bool) -> None:
        pass                                   # autocommit: every write is already on disk (WAL)

    def close(self, info: BagInfo) -> None:
        self._db.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)",
                         (9, info.inner_metadata_yaml()))
        self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        self._db.execute("PRAGMA journal_mode=DELETE")       # one self-contained .db3 file at the end
        self._db.close()


class BagWriter:
    """Write one rosbag2 bag directory. ``path`` must not exist (a bag is never overwritten)."""

    def __init__(self, path: str | Path, storage: str = "mcap", compression: str = "none",
                 split_max_duration_s: float = 0.0, split_max_bytes: int = 0, flush_period_s: float = 0.5,
                 fsync: bool = False, mcap_chunk_bytes: int = 1 << 20, custom_data: dict[str, str] | None = None):
        if storage not in STORAGES:
            raise BagError(f"storage: {storage!r} is not one of {sorted(STORAGES)}")
        if compression not in COMPRESSIONS:
            raise BagError(f"compression: {compression!r} is not one of {COMPRESSIONS}")
        if compression != "none" and storage != "mcap":
            raise BagError(f"compression: {compression!r} needs storage mcap (sqlite3 stores messages uncompressed)")
        for name, v in (("split_max_duration_s", split_max_duration_s), ("split_max_bytes", split_max_bytes),
                        ("flush_period_s", flush_period_s)):
            if not v >= 0:
                raise BagError(f"{name}: {v!r} must be >= 0")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: a bag is never overwritten")
        self.path.mkdir(parents=True)
        self.storage, self.compression = storage, compression
        self.split_max_ns = int(split_max_duration_s * 1e9)
        self.split_max_bytes = int(split_max_bytes)
        self.flush_period_s, self.fsync, self.chunk_bytes = flush_period_s, fsync, mcap_chunk_bytes
        self.info = BagInfo(storage, compression=compression, custom_data=dict(custom_data or {}))
        self._topics: dict[str, int] = {}
        self._file = None
        self._last_flush = time.monotonic()
        self.closed = False
        self._open_file()

    # --- files ------------------------------------------------------------------------------
    def _open_file(self) -> None:
        path = storage_file(self.path, len(self.info.files), self.storage)
        self._file = (_McapFile(path, self.compression, self.chunk_bytes) if self.storage == "mcap"
                      else _SqliteFile(path, self.fsync))
        self.info.files.append(FileRecord(path.name))
        self._file_bytes = 0
        for i, t in enumerate(self.info.topics):
            self._file.add_topic(i, t)
        self._file.flush(self.fsync)

    def _split(self) -> None:
        self._file.close(self.info)
        write_metadata(self.path, self.info)
        self._open_file()

    # --- API --------------------------------------------------------------------------------
    @property
    def topics(self) -> list[TopicRecord]:
        return self.info.topics

    def has_topic(self, name: str) -> bool:
        return name in self._topics

    def add_topic(self, name: str, msgtype: str, offered_qos: list, info=None) -> int:
        """Register a topic; raises BagError for a type not in the Jazzy store or a topic seen twice."""
        if name in self._topics:
            raise BagError(f"{self.path}: topic {name} added twice")
        t = TopicRecord(name, info or type_info(msgtype), list(offered_qos))
        self.info.topics.append(t)
        index = len(self.info.topics) - 1
        self._file.add_topic(index, t)
        self._topics[name] = index
        return index

    def write(self, topic: str | int, log_time_ns: int, data: bytes) -> None:
        index = self._topics[topic] if isinstance(topic, str) else topic
        f = self.info.files[-1]
        if f.count and ((self.split_max_ns and log_time_ns - f.start_ns >= self.split_max_ns) or
                        (self.split_max_bytes and self._file_bytes >= self.split_max_bytes)):
            self._split()
            f = self.info.files[-1]
        self._file.write(index, log_time_ns, bytes(data))
        self._file_bytes += len(data)
        self.info.topics[index].count += 1
        f.add(log_time_ns)

    def poll(self, now_monotonic_s: float | None = None) -> bool:
        """Flush if ``flush_period_s`` has passed (call it often); True if it flushed."""
        now = time.monotonic() if now_monotonic_s is None else now_monotonic_s
        if now - self._last_flush < self.flush_period_s:
            return False
        self.flush()
        self._last_flush = now
        return True

    def flush(self) -> None:
        self._file.flush(self.fsync)

    def close(self) -> Path:
        if not self.closed:
            self._file.close(self.info)
            write_metadata(self.path, self.info)
            self.closed = True
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
