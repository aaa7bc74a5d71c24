"""Turn what a killed or crashed recorder left on disk into a clean bag, without touching the input.

* MCAP files are read record by record (``mcap.StreamReader``) up to the first damaged or missing
  byte: every complete chunk survives (the recorder flushes a chunk every ``flush_period_s``);
  schemas and channels come from the file itself.
* sqlite3 files are copied (with their ``-wal``) to a scratch directory first, since opening a WAL
  database writes to it, then read row by row.
* A missing ``metadata.yaml`` is not needed: the storage files are found by name (``*_N.mcap``,
  ``*_N.db3``) and taken in index order.

The output is a new bag (same storage) written by :class:`BagWriter`; a report says what was found.
"""
from __future__ import annotations

import re
import shutil
import sqlite3
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from .bag_format import STORAGES, BagError, TypeInfo, qos_from_yaml
from .bag_writer import BagWriter


@dataclass
class FileReport:
    path: str
    messages: int = 0
    complete: bool = True
    problem: str = ""


@dataclass
class SalvageReport:
    source: str
    output: str
    files: list[FileReport] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)
    skipped_topics: dict[str, str] = field(default_factory=dict)

    @property
    def messages(self) -> int:
        return sum(self.topics.values())

    def text(self) -> str:
        lines = [f"salvaged {self.source} -> {self.output}: {self.messages} messages"]
        for f in self.files:
            state = "complete" if f.complete else f"cut short: {f.problem}"
            lines.append(f"  {f.path}: {f.messages} messages, {state}")
        for t, n in sorted(self.topics.items()):
            lines.append(f"  {t}: {n}")
        for t, why in sorted(self.skipped_topics.items()):
            lines.append(f"  skipped {t}: {why}")
        return "\n".join(lines)


def _index(p: Path) -> int:
    m = re.search(r"_(\d+)\.(mcap|db3)$", p.name)
    return int(m.group(1)) if m else 0


def storage_files(bag: Path) -> tuple[str, list[Path]]:
    found = {s: sorted(bag.glob(f"*{ext}"), key=_index) for s, ext in STORAGES.items()}
    kinds = [s for s, files in found.items() if files]
    if not kinds:
        raise BagError(f"{bag}: no .mcap or .db3 storage file in it: nothing to salvage")
    if len(kinds) > 1:
        raise BagError(f"{bag}: holds both .mcap and .db3 files: salvage one storage at a time")
    return kinds[0], found[kinds[0]]


class _Out:
    """Topics are registered on first message, with the type definition found in the input."""

    def __init__(self, writer: BagWriter, report: SalvageReport):
        self.w, self.report = writer, report

    def topic(self, name: str, msgtype: str, msgdef: str, rihs01: str, qos_text) -> bool:
        if self.w.has_topic(name):
            return True
        if name in self.report.skipped_topics:
            return False
        try:
            qos = qos_from_yaml(qos_text)
        except Exception as e:      # noqa: BLE001 - damaged QoS text: keep the messages, drop the QoS
            self.report.skipped_topics.setdefault(f"{name} (QoS)", f"unreadable offered QoS: {e}")
            qos = []
        self.w.add_topic(name, msgtype, qos, info=TypeInfo(msgtype, msgdef, rihs01 or ""))
        self.report.topics[name] = 0
        return True

    def write(self, name: str, t_ns: int, data: bytes) -> None:
        self.w.write(name, t_ns, data)
        self.report.topics[name] += 1


def _mcap(path: Path, out: _Out, rep: FileReport) -> None:
    """Every chunk that reads and matches its CRC; a damaged chunk is skipped (and said), reading
    stops at the first torn record (the end of what a killed recorder wrote)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    bad_chunks = 0

    def handle(rec) -> None:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            sc = schemas.get(ch.schema_id) if ch else None
            if ch is None or sc is None:
                return
            if out.topic(ch.topic, sc.name, sc.data.decode(errors="replace"), ch.metadata.get("topic_type_hash", ""),
                         ch.metadata.get("offered_qos_profiles", "")):
                out.write(ch.topic, rec.log_time, rec.data)
                rep.messages += 1

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    try:
                        inner = breakup_chunk(rec, validate_crc=True)
                    except Exception:       # noqa: BLE001 - CRC mismatch or undecompressible
                        bad_chunks += 1
                        continue
                    for r in inner:
                        handle(r)
                else:
                    handle(rec)
        except Exception as e:      # noqa: BLE001 - the torn tail: EndOfFile, struct/zstd errors, bad lengths
            rep.complete = False
            rep.problem = f"{type(e).__name__}: {e}"[:200]
    if bad_chunks:
        rep.complete = False
        rep.problem = (rep.problem + "; " if rep.problem else "") + f"{bad_chunks} damaged chunk(s) skipped"


def _sqlite(path: Path, out: _Out, rep: FileReport) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / path.name
        shutil.copy2(path, copy)
        for suffix in ("-wal", "-shm"):
            side = path.with_name(path.name + suffix)
            if side.exists():
                shutil.copy2(side, copy.with_name(copy.name + suffix))
        try:
            db = sqlite3.connect(copy)
            defs = {r[0]: (r[1], r[2]) for r in db.execute(
                "SELECT topic_type, encoded_message_definition, type_description_hash FROM message_definitions")}
            topics = {}
            for tid, name, msgtype, qos_text in db.execute(
                    "SELECT id, name, type, offered_qos_profiles FROM topics"):
                msgdef, rihs = defs.get(msgtype, ("", ""))
                topics[tid] = name if out.topic(name, msgtype, msgdef, rihs, qos_text) else None
            for tid, t_ns, data in db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
                name = topics.get(tid)
                if name is not None:
                    out.write(name, t_ns, data)
                    rep.messages += 1
            db.close()
        except sqlite3.DatabaseError as e:
            rep.complete = False
            rep.problem = f"sqlite3: {e}"


def salvage(bag: str | Path, output: str | Path | None = None, progress=None) -> SalvageReport:
    """Salvage ``bag`` (a bag directory, or a single storage file) into ``output`` (default
    ``<bag>_salvaged``); raises BagError if there is nothing readable at all."""
    bag = Path(bag)
    if bag.is_file():
        storage = next((s for s, ext in STORAGES.items() if bag.suffix == ext), None)
        if storage is None:
            raise BagError(f"{bag}: not a .mcap or .db3 file")
        files = [bag]
        default_out = bag.with_name(bag.stem + "_salvaged")
    elif bag.is_dir():
        storage, files = storage_files(bag)
        default_out = bag.with_name(bag.name + "_salvaged")
    else:
        raise BagError(f"{bag}: no such bag")
    out_path = Path(output) if output else default_out
    if out_path.exists():
        raise BagError(f"{out_path} exists already: give another --out")
    rep = SalvageReport(str(bag), str(out_path))
    writer = BagWriter(out_path, storage=storage, flush_period_s=0.0,
                       custom_data={"salvaged_from": str(bag.resolve())})
    out = _Out(writer, rep)
    try:
        for f in files:
            if progress:
                progress(f"reading {f.name}")
            fr = FileReport(f.name)
            (_mcap if storage == "mcap" else _sqlite)(f, out, fr)
            rep.files.append(fr)
    finally:
        writer.close()
    if rep.messages == 0:
        shutil.rmtree(out_path)
        problems = "; ".join(f"{f.path}: {f.problem or 'no messages'}" for f in rep.files)
        raise BagError(f"{bag}: no readable message ({problems})")
    return rep
