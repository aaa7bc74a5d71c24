"""Read any rosbag2 bag (MCAP or sqlite3, this suite's or anyone's) through rosbags, with errors that
name the file and the topic instead of a traceback. Types the Jazzy store lacks are taken from the
definitions stored in the bag; a topic whose type cannot be decoded is reported, not fatal."""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader

from .bag_format import BagError, typestore


@dataclass(frozen=True)
class TopicMeta:
    name: str
    msgtype: str
    count: int
    offered_qos: list
    msgdef: str


def _bags_inside(path: Path) -> list[Path]:
    """Bags one level down (a `quadfly fly` folder holds its bag in ``bag/``, ``bag_salvaged/``)."""
    return sorted(d for d in path.iterdir() if d.is_dir() and (d / "metadata.yaml").exists())


def _describe(path: Path, e: Exception) -> str:
    text = str(e) or type(e).__name__
    storage = [f for f in path.glob("*") if f.suffix in (".mcap", ".db3")] if path.is_dir() else []
    inside = _bags_inside(path) if path.is_dir() and not storage else []
    if inside and not (path / "metadata.yaml").exists():
        best = next((d for d in inside if d.name == "bag_salvaged"), inside[0])
        return f"{path} is a folder, not a bag: the bag is {best}" + (
            f" (it also holds {', '.join(str(d) for d in inside if d != best)})" if len(inside) > 1 else "")
    if not (path / "metadata.yaml").exists() and path.is_dir():
        return f"{path}: no metadata.yaml (an interrupted recording?): try `quadfly bag salvage {path}` ({text})"
    if any(w in text.lower() for w in ("magic", "footer", "summary", "truncat", "unexpected end", "eof")):
        return f"{path}: the storage file is unfinished or damaged: try `quadfly bag salvage {path}` ({text})"
    return f"{path}: cannot read it as a bag: {text}"


def verify_mcap(path: Path) -> str | None:
    """None if every record and chunk of the file reads and every chunk matches its CRC."""
    from mcap.stream_reader import StreamReader
    try:
        with open(path, "rb") as f:
            for _ in StreamReader(f, validate_crcs=True).records:
                pass
    except Exception as e:          # noqa: BLE001 - CRC mismatch, bad length, torn record, ...
        return f"{type(e).__name__}: {e}"[:300]
    return None


class Bag:
    """An open bag. ``with Bag(path) as bag: for topic, t_ns, raw in bag.messages(): ...``"""

    def __init__(self, path: str | Path, verify: bool = True):
        """``verify``: check every MCAP chunk's CRC first (~4 ms per MB), so that damaged bytes inside
        a chunk are an error here rather than silently missing or wrong messages."""
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        if self.path.is_file() and self.path.suffix in (".mcap", ".db3"):
            raise BagError(f"{self.path}: a storage file, not a bag: give its directory ({self.path.parent})")
        try:
            self._reader = AnyReader([self.path], default_typestore=typestore())
            self._reader.open()
        except Exception as e:      # noqa: BLE001 - whatever a damaged file makes the reader raise
            raise BagError(_describe(self.path, e)) from None
        if verify:
            for f in sorted(self.path.glob("*.mcap")):
                problem = verify_mcap(f)
                if problem:
                    self._reader.close()
                    raise BagError(f"{f}: {problem}: the file is damaged; `quadfly bag salvage {self.path}` "
                                   "keeps its intact chunks")
        self.warnings: list[str] = []
        self._conns = {}
        for c in self._reader.connections:
            self._conns.setdefault(c.topic, []).append(c)
        self.topics: dict[str, TopicMeta] = {}
        for name, cs in self._conns.items():
            c = cs[0]
            q = getattr(c.ext, "offered_qos_profiles", []) or []
            self.topics[name] = TopicMeta(name, c.msgtype, sum(x.msgcount for x in cs), list(q), c.msgdef.data
                                          if hasattr(c.msgdef, "data") else str(c.msgdef))

    @property
    def start_ns(self) -> int:
        return self._reader.start_time

    @property
    def end_ns(self) -> int:
        return self._reader.end_time

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time [ns], serialized CDR) in log-time order."""
        if topics is None:
            conns = self._reader.connections
        else:
            conns = [c for t in topics for c in self._conns.get(t, [])]
            if not conns:
                return
        try:
            for c, t_ns, raw in self._reader.messages(connections=conns):
                yield c.topic, t_ns, raw
        except Exception as e:      # noqa: BLE001 - as above
            raise BagError(_describe(self.path, e)) from None

    def decode(self, topic: str, raw: bytes):
        """The message as a rosbags dataclass; BagError naming the topic if it cannot be decoded."""
        msgtype = self.topics[topic].msgtype
        try:
            return self._reader.deserialize(raw, msgtype)
        except Exception as e:        # noqa: BLE001 - any decoder failure is this topic's problem
            raise BagError(f"{self.path}: topic {topic} ({msgtype}): cannot decode a message: {e}") from None

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, object]]:
        """Decoded messages; a topic that fails to decode is reported once in ``warnings`` and skipped."""
        bad: set[str] = set()
        for topic, t_ns, raw in self.messages(topics):
            if topic in bad:
                continue
            try:
                yield topic, t_ns, self.decode(topic, raw)
            except BagError as e:
                bad.add(topic)
                self.warnings.append(str(e))

    def close(self) -> None:
        self._reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
