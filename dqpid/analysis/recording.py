"""Read a DQPID run back from its MCAP file(s) alone, tolerating a writer that was killed.

`read_run(path)` reads `run.mcap` and then `run.part1.mcap`, `run.part2.mcap`, ... while they
exist, as one recording. Each part is read sequentially (no seeking, no summary needed): records
are taken until the footer or the first incomplete or corrupt record (CRCs are checked), so a file
whose writer died keeps everything up to its last flush and reports the bytes after it as lost.
The newest part may hold nothing readable yet (a restarted logger has just opened it): it is
then left out and counted as lost, and the recording is not complete.

Messages are decoded by schema name (`dqpid.<tag>` into the msgspec type with that tag,
`foxglove.PoseInFrame` into schemas.foxglove.PoseInFrame) leniently: unknown fields are ignored
and missing fields take their defaults, so recordings from older schema versions stay readable.
A file that is not MCAP, or an MCAP without DQPID's "dqpid.run" metadata, raises RecordingError.
A part that `dqpid recover` rewrote (dqpid/recovery.py) is complete; what it lost when its writer
died is in `recovered` and counted in `lost_bytes`.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import msgspec
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from dqpid.errors import RecordingError
from dqpid.mcap_writer import MAGIC
from dqpid.recording import (
    COUNTS_METADATA,
    DROPPED_METADATA,
    RUN_METADATA,
    SCHEMA_PREFIX,
    part_path,
)
from dqpid.recovery import DAMAGE, RECOVERED_METADATA
from dqpid.schemas.foxglove import POSE_IN_FRAME, PoseInFrame
from dqpid.schemas.messages import TYPES_BY_TAG, RunMetadata

T = TypeVar("T", bound=msgspec.Struct)
_DAMAGE = DAMAGE


@dataclass(frozen=True)
class RecordedMessage:
    """One decoded message with its MCAP times."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    message: msgspec.Struct


@dataclass(frozen=True)
class RunRecording:
    """Everything a recording holds, plus what reading it found missing."""

    metadata: RunMetadata
    parts: tuple[Path, ...]
    records: tuple[RecordedMessage, ...]  # in file order
    counts: dict[str, int]  # decoded messages per topic
    recorder_counts: dict[str, int] | None  # per topic as the recorder reported; None if unfinished
    dropped: dict[str, int]  # messages the recorder refused, by reason
    undecodable: dict[str, int]  # messages that did not decode with their schema, per topic
    unknown_topics: tuple[str, ...]  # channels whose schema this reader does not know
    complete: bool  # every part ended with its footer
    lost_bytes: int  # bytes after the last intact record, over all parts (recovered ones too)
    # Parts `dqpid recover` rewrote after their writer died: {path, messages, lost_bytes}.
    recovered: tuple[dict[str, object], ...] = ()

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(sorted(self.counts))

    def messages(self, topic: str) -> list[msgspec.Struct]:
        """The messages of one topic in order; RecordingError if the recording has no such topic."""
        if topic not in self.counts:
            raise RecordingError(
                f"{self.parts[0]}: no channel {topic!r}; recorded topics: {list(self.topics)}")
        return [r.message for r in self.records if r.topic == topic]

    def of_type(self, cls: type[T]) -> list[T]:
        """Every message of one type, over all topics; RecordingError if there is none."""
        found: list[T] = [r.message for r in self.records if isinstance(r.message, cls)]
        if not found:
            raise RecordingError(f"{self.parts[0]}: no {cls.__name__} messages recorded")
        return found


@dataclass
class _Part:
    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    records: list[RecordedMessage] = field(default_factory=list)
    undecodable: dict[str, int] = field(default_factory=dict)
    unknown: set[str] = field(default_factory=set)
    complete: bool = False
    lost_bytes: int = 0


def _schema_type(name: str) -> type[msgspec.Struct] | None:
    found: type[msgspec.Struct] | None = None
    if name == POSE_IN_FRAME:
        found = PoseInFrame
    elif name.startswith(SCHEMA_PREFIX):
        found = TYPES_BY_TAG.get(name.removeprefix(SCHEMA_PREFIX))
    return found




def _not_mcap(path: Path, size: int) -> str:
    """Why a file whose first record does not read is no MCAP recording, in words."""
    if size == 0:
        return "an empty file, not an MCAP recording"
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if head == MAGIC:
        return f"an MCAP file cut short or damaged before its first record ({size} bytes)"
    if MAGIC.startswith(head):
        return f"an MCAP file cut short after {size} bytes"
    text = head.isascii() and all(32 <= b < 127 or b in b"\t\r\n" for b in head)
    return "not an MCAP file" + (" (it starts with text)" if text else
                                 " (it does not start with MCAP's magic bytes)")


def _records(path: Path, size: int, f: Any) -> Iterator[tuple[Any, int]]:
    """(record, end offset of the last intact record) until the end or the first damage."""
    reader = StreamReader(f, validate_crcs=True, record_size_limit=max(size, 1))
    it = iter(reader.records)
    started = False
    while True:
        try:
            record = next(it)
        except StopIteration:
            return
        except _DAMAGE as exc:
            if not started:
                raise RecordingError(f"{path}: {_not_mcap(path, size)}") from exc
            return
        started = True
        yield record, f.tell()


def _read_part(path: Path) -> _Part:
    part = _Part(path)
    size = path.stat().st_size
    schemas: dict[int, type[msgspec.Struct] | None] = {}
    channels: dict[int, tuple[str, type[msgspec.Struct] | None]] = {}
    decoders: dict[type[msgspec.Struct], msgspec.json.Decoder[Any]] = {}
    good_end = 0
    with open(path, "rb") as f:
        for record, end in _records(path, size, f):
            good_end = end
            if isinstance(record, Schema):
                schemas[record.id] = _schema_type(record.name)
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas.get(record.schema_id))
            elif isinstance(record, Metadata):
                part.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Message):
                _decode_into(part, record, channels, decoders)
            elif isinstance(record, Footer):
                part.complete = True
    part.lost_bytes = 0 if part.complete else size - good_end
    return part


def _decode_into(part: _Part, record: Message, channels: dict[int, Any],
                 decoders: dict[type[msgspec.Struct], msgspec.json.Decoder[Any]]) -> None:
    topic, cls = channels.get(record.channel_id, (f"<channel {record.channel_id}>", None))
    if cls is None:
        part.unknown.add(topic)
        return
    decoder = decoders.setdefault(cls, msgspec.json.Decoder(cls))
    try:
        msg = decoder.decode(record.data)
    except (msgspec.ValidationError, msgspec.DecodeError):
        part.undecodable[topic] = part.undecodable.get(topic, 0) + 1
        return
    part.records.append(RecordedMessage(topic, record.log_time, record.publish_time, msg))


def _run_metadata(part: _Part) -> RunMetadata:
    raw = part.metadata.get(RUN_METADATA)
    if raw is None and not part.complete and not part.metadata:
        raise RecordingError(
            f"{part.path}: an MCAP file cut short before its {RUN_METADATA!r} metadata "
            f"(after {part.path.stat().st_size - part.lost_bytes} readable bytes): nothing of "
            f"the run can be recovered from it")
    if raw is None:
        raise RecordingError(
            f"{part.path}: an MCAP file but not a DQPID recording (no {RUN_METADATA!r} metadata; "
            f"found {sorted(part.metadata)})")
    try:
        return msgspec.convert({
            "run_id": raw.get("run_id", ""), "scenario_toml": raw.get("scenario_toml", ""),
            "seed": int(raw.get("seed", "0")), "scenario_name": raw.get("scenario_name", ""),
            "versions": json.loads(raw.get("versions", "{}")),
            "git_revision": raw.get("git_revision", ""),
            "schema_version": int(raw.get("schema_version", "1")),
            "wall_t_ns": int(raw.get("wall_t_ns", "0")),
        }, RunMetadata)
    except (ValueError, msgspec.ValidationError) as exc:
        raise RecordingError(f"{part.path}: bad {RUN_METADATA!r} metadata: {exc}") from None


def _int_map(raw: dict[str, str] | None) -> dict[str, int]:
    return {k: int(v) for k, v in (raw or {}).items()}


def _latest_dropped(parts: list[_Part]) -> dict[str, int]:
    # Each part's finish writes the run's drops so far; the last finished part has them all.
    for p in reversed(parts):
        if DROPPED_METADATA in p.metadata:
            return _int_map(p.metadata[DROPPED_METADATA])
    return {}


def read_run(path: str | Path) -> RunRecording:
    """Read a recording (and its part files) into a RunRecording; see the module docstring."""
    first = Path(path)
    if not first.is_file():
        raise RecordingError(f"{first}: recording not found")
    paths: list[Path] = []
    while part_path(first, len(paths)).is_file():
        paths.append(part_path(first, len(paths)))
    parts: list[_Part] = []
    metas: list[RunMetadata] = []
    unread = 0  # bytes of a newest part that holds nothing readable yet
    for i, part_file in enumerate(paths):
        try:
            part = _read_part(part_file)
            meta = _run_metadata(part)
        except RecordingError:
            if i == 0 or i < len(paths) - 1:
                raise
            # A logger restarted a moment ago has opened its part but not yet written its
            # header and metadata: the run so far is in the earlier parts.
            unread = part_file.stat().st_size
            break
        parts.append(part)
        metas.append(meta)
    if any(m.run_id != metas[0].run_id for m in metas):
        raise RecordingError(f"{first}: part files belong to different runs "
                             f"{sorted({m.run_id for m in metas})}")
    records = tuple(r for p in parts for r in p.records)
    counts: dict[str, int] = {}
    undecodable: dict[str, int] = {}
    for r in records:
        counts[r.topic] = counts.get(r.topic, 0) + 1
    recorder: dict[str, int] = {}
    for p in parts:
        for k, v in p.undecodable.items():
            undecodable[k] = undecodable.get(k, 0) + v
        for k, v in _int_map(p.metadata.get(COUNTS_METADATA)).items():
            recorder[k] = recorder.get(k, 0) + v
    complete = all(p.complete for p in parts) and len(parts) == len(paths)
    recovered = tuple(_recovered(p) for p in parts if RECOVERED_METADATA in p.metadata)
    return RunRecording(
        metadata=metas[0], parts=tuple(p.path for p in parts), records=records, counts=counts,
        # A recovered part lost its writer's counts with its end.
        recorder_counts=recorder if complete and not recovered else None,
        dropped=_latest_dropped(parts), undecodable=undecodable,
        unknown_topics=tuple(sorted(set().union(*(p.unknown for p in parts)))),
        complete=complete, lost_bytes=sum(p.lost_bytes for p in parts) + unread
        + sum(int(str(r["lost_bytes"])) for r in recovered), recovered=recovered,
    )


def _recovered(part: _Part) -> dict[str, object]:
    raw = part.metadata[RECOVERED_METADATA]
    try:
        out: dict[str, object] = {"path": str(part.path),
                                  "messages": int(raw.get("messages", "0")),
                                  "lost_bytes": int(raw.get("lost_bytes", "0"))}
    except ValueError:
        raise RecordingError(f"{part.path}: bad {RECOVERED_METADATA!r} metadata: {raw}") from None
    if raw.get("torn_copy"):  # recovered in place: the torn original, beside it
        out["torn_copy"] = str(part.path.with_name(Path(raw["torn_copy"]).name))
    return out
