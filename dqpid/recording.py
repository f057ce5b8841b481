"""MCAP recording of a run: one channel per key expression, JSON messages, JSON Schema per type.

Layout of a recording (what `dqpid.analysis.recording.read_run` relies on):
- Header library "dqpid/<version>"; a Metadata record "dqpid.run" right after the header with
  the run's RunMetadata (scenario TOML, seed, versions, git revision, schema version), and one
  "dqpid.part" {"index"} naming the part.
- Channels are created lazily, one per topic (key expression) and message type, message
  encoding "json"; every channel has a schema, encoding "jsonschema", named "dqpid.<tag>" (or
  "foxglove.PoseInFrame"). Only the types the topic table allows on a key are recorded there,
  so a publish/subscribe key has exactly one channel (the query key may have two).
- Each PlantState is also written as a foxglove.PoseInFrame on `plant/<plant>/pose`.
- At finish: the last chunk, then Metadata "dqpid.counts" (messages written per topic in this
  part) and "dqpid.dropped" (messages refused so far, by reason: a MessageError reason when the
  message would not pass the receiving edge, e.g. non_finite since JSON would turn NaN into null;
  wrong_type; unknown_topic; finished), then MCAP's summary and footer.

Times: log_time is the wall clock (ns since the Unix epoch) when the recorder received the
message, unless the caller passes one; publish_time is the message's simulated `t_ns` when it has
one, else log_time. Foxglove plays back by log_time; analysis uses the messages' own fields.

Kill safety: `flush()` closes the open chunk (zstd), writes it and its message index, flushes the
file and fsyncs it. Records up to the last flush are complete on disk, so after a kill -9 a
reader recovers them and stops at the first incomplete record. `write` flushes when
`flush_interval_s` has passed; an owner that may sit idle calls `maybe_flush()` from its loop.
With `part_bytes`, a flush that finds the file larger finishes it and continues in
`<stem>.part1.mcap`, `<stem>.part2.mcap`, ... (each part is a complete, self-describing MCAP).
`first_part` starts at a later part (a restarted logger continues its run's recording after the
part its predecessor left unfinished; the reader goes on past an unfinished part).

Not thread-safe: one owner (the logger's loop) calls every method.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import IO, Any

from dqpid import topics
from dqpid.errors import BusError, MessageError
from dqpid.mcap_writer import McapWriter
from dqpid.schemas.foxglove import POSE_IN_FRAME, POSE_IN_FRAME_SCHEMA, pose_from_state
from dqpid.schemas.messages import (
    SCHEMA_VERSION,
    Message,
    PlantState,
    RunMetadata,
    decode_message,
    encode_message,
    json_schema_for,
    tag_of,
    to_json_bytes,
)

log = logging.getLogger(__name__)

RUN_METADATA = "dqpid.run"
PART_METADATA = "dqpid.part"
COUNTS_METADATA = "dqpid.counts"
DROPPED_METADATA = "dqpid.dropped"
SCHEMA_PREFIX = "dqpid."
RECORDING_FILE = "run.mcap"  # a run's recording in its output folder (parts: run.partN.mcap)


def git_revision() -> str:
    """The commit of the installed DQPID source ("" when it is not a git checkout)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, cwd=Path(__file__).parent, check=False)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def software_versions() -> dict[str, str]:
    """Installed versions of DQPID and what a run's results depend on (for RunMetadata)."""
    found: dict[str, str] = {}
    for dist in ("dqpid", "numpy", "msgspec", "eclipse-zenoh", "mujoco", "mcap"):
        try:
            found[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            found[dist] = "absent"
    return found


def part_path(path: str | Path, index: int) -> Path:
    """Path of part `index` of a recording: run.mcap, run.part1.mcap, run.part2.mcap, ..."""
    p = Path(path)
    return p if index == 0 else p.with_name(f"{p.stem}.part{index}{p.suffix}")


def run_metadata_record(meta: RunMetadata) -> dict[str, str]:
    """RunMetadata as the string map of an MCAP Metadata record."""
    return {
        "run_id": meta.run_id, "scenario_name": meta.scenario_name,
        "scenario_toml": meta.scenario_toml, "seed": str(meta.seed),
        "versions": json.dumps(meta.versions, sort_keys=True), "git_revision": meta.git_revision,
        "schema_version": str(meta.schema_version), "wall_t_ns": str(meta.wall_t_ns),
    }


def payload_tags(topic: str) -> frozenset[str]:
    """Message tags the topic table allows on `topic` (empty: not a recordable topic)."""
    try:
        spec = topics.match(topic)[0]
    except BusError:
        return frozenset()
    return frozenset(spec.payload.split("/")) if spec.kind in ("pubsub", "query") else frozenset()


class _Part:
    """One open MCAP file and its lazily registered schemas and channels."""

    def __init__(self, path: Path, chunk_size: int) -> None:
        self.path = path
        self.file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.writer = McapWriter(self.file, chunk_size=chunk_size)  # zstd chunks, indexed
        self.schemas: dict[str, int] = {}
        self.channels: dict[tuple[str, str], int] = {}
        self.counts: dict[str, int] = {}

    def channel(self, topic: str, schema_name: str, schema: Callable[[], dict[str, Any]]) -> int:
        # Keyed by (topic, schema): a pubsub key carries one type, the query key two.
        if (topic, schema_name) not in self.channels:
            if schema_name not in self.schemas:
                self.schemas[schema_name] = self.writer.register_schema(
                    schema_name, "jsonschema", json.dumps(schema()).encode())
            self.channels[topic, schema_name] = self.writer.register_channel(
                topic, "json", self.schemas[schema_name],
                metadata={"schema_version": str(SCHEMA_VERSION)})
        return self.channels[topic, schema_name]

    def sync(self) -> None:
        self.writer.flush()
        os.fsync(self.file.fileno())

    def close(self, dropped: dict[str, int]) -> None:
        self.writer.flush()  # the last chunk first, so the counts follow every message
        self.writer.add_metadata(COUNTS_METADATA, {k: str(v) for k, v in self.counts.items()})
        self.writer.add_metadata(DROPPED_METADATA, {k: str(v) for k, v in dropped.items()})
        self.writer.finish()
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()


class McapRecorder:
    """Writes a run's messages to MCAP; use as a context manager, `finish()` is idempotent."""

    def __init__(
        self, path: str | Path, metadata: RunMetadata, *, flush_interval_s: float = 1.0,
        chunk_size: int = 1024 * 1024, part_bytes: int | None = None, first_part: int = 0,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.path = Path(path)
        self.metadata = metadata
        self.flush_interval_s = flush_interval_s
        self._chunk_size = chunk_size
        self._part_bytes = part_bytes
        self._clock_ns = clock_ns
        self._counts: dict[str, int] = {}
        self._dropped: dict[str, int] = {}
        self._parts: list[Path] = []
        self._finished = False
        self._payloads: dict[str, frozenset[str]] = {}  # topic -> tags the table allows
        self._pose_topics: dict[str, str] = {}  # plant id -> its pose key
        self._index = first_part
        self._part = self._open_part(first_part)
        self._last_flush = time.monotonic()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (all parts)."""
        return dict(self._counts)

    @property
    def dropped(self) -> dict[str, int]:
        """Messages refused, by reason (MessageError reasons, unknown_topic, finished)."""
        return dict(self._dropped)

    @property
    def parts(self) -> tuple[Path, ...]:
        return tuple(self._parts)

    def _open_part(self, index: int) -> _Part:
        part = _Part(part_path(self.path, index), self._chunk_size)
        part.writer.start(profile="", library=f"dqpid/{software_versions()['dqpid']}")
        part.writer.add_metadata(RUN_METADATA, run_metadata_record(self.metadata))
        part.writer.add_metadata(PART_METADATA, {"index": str(index)})
        part.sync()  # from here on the file is a readable MCAP prefix
        self._parts.append(part.path)
        return part

    def write(self, topic: str, msg: Message, *, log_time_ns: int | None = None,
              checked: bool = False) -> bool:
        """Record one message on `topic`; False (and counted as dropped) if it was refused.

        `checked`: the message came out of `decode_message` (e.g. the logger's subscription),
        so the edge's validation has run already and is not repeated here.
        """
        reason = self._refusal(topic, msg, checked)
        if reason is not None:
            self._dropped[reason] = self._dropped.get(reason, 0) + 1
            return False
        log_ns = self._clock_ns() if log_time_ns is None else log_time_ns
        publish_ns = getattr(msg, "t_ns", log_ns)
        cls = type(msg)
        self._add(topic, SCHEMA_PREFIX + tag_of(cls), lambda: json_schema_for(cls),
                  to_json_bytes(msg), log_ns, publish_ns)
        if isinstance(msg, PlantState):
            pose = pose_from_state(msg, log_ns)
            self._add(self._pose_topic(msg.plant_id), POSE_IN_FRAME,
                      lambda: POSE_IN_FRAME_SCHEMA, to_json_bytes(pose), log_ns, publish_ns)
        self.maybe_flush()
        return True

    def _pose_topic(self, plant_id: str) -> str:
        # Built once per plant: building and checking a key costs as much as encoding a pose.
        if plant_id not in self._pose_topics:
            self._pose_topics[plant_id] = topics.plant_pose(self.metadata.run_id, plant_id)
        return self._pose_topics[plant_id]

    def _refusal(self, topic: str, msg: Message, checked: bool) -> str | None:
        if self._finished:
            return "finished"
        if topic not in self._payloads:
            self._payloads[topic] = payload_tags(topic)
        allowed = self._payloads[topic]
        if not allowed:
            return "unknown_topic"
        if tag_of(type(msg)) not in allowed:
            return "wrong_type"
        if checked:
            return None
        try:  # the receiving edge's validation: JSON would silently turn NaN into null
            decode_message(encode_message(msg), type(msg))
        except MessageError as exc:
            log.warning("not recording a %s on %s: %s", type(msg).__name__, topic, exc)
            return exc.reason
        return None

    def _add(self, topic: str, schema_name: str, schema: Callable[[], dict[str, Any]], data: bytes,
             log_ns: int, publish_ns: int) -> None:
        channel = self._part.channel(topic, schema_name, schema)
        self._part.writer.add_message(channel, log_time=log_ns, data=data, publish_time=publish_ns)
        self._part.counts[topic] = self._part.counts.get(topic, 0) + 1
        self._counts[topic] = self._counts.get(topic, 0) + 1

    def maybe_flush(self) -> bool:
        """Flush if `flush_interval_s` has passed since the last flush; True if it flushed."""
        if self._finished or time.monotonic() - self._last_flush < self.flush_interval_s:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Make everything written so far durable and readable (see the module docstring)."""
        if self._finished:
            return
        self._part.sync()
        self._last_flush = time.monotonic()
        if self._part_bytes is not None and self._part.file.tell() >= self._part_bytes:
            self._part.close(self._dropped)
            self._index += 1
            self._part = self._open_part(self._index)

    def finish(self) -> None:
        """Write counts, summary and footer and close the file; later calls do nothing."""
        if self._finished:
            return
        self._finished = True
        self._part.close(self._dropped)

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()
