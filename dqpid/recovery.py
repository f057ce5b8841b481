"""Make a torn MCAP file complete again: every intact record, rewritten with a summary and footer.

A logger killed with SIGKILL (or a disk that filled up) leaves a file whose records are whole up
to its last flush but which has no summary and no footer; readers that start from the footer
(the mcap library's `make_reader`, most MCAP tools) cannot open it. `recover` reads it as a
stream up to the first incomplete or corrupt record (CRCs checked), writes what it read with
`McapWriter` into a complete, chunked and indexed MCAP, and adds one Metadata record
"dqpid.recovered" (`source_bytes`, `lost_bytes`, `messages`, and in place `torn_copy`) so the
loss stays on record.

Invariants:
- Nothing intact is left out: schemas, channels (their ids renumbered consistently), messages
  (times, sequence and bytes unchanged, in file order) and metadata records. Attachments are
  not carried over (DQPID writes none) and are counted.
- In place, the original is replaced only once the new file is complete and fsynced
  (temporary file in the same folder, then rename), and the torn original is kept beside it as
  FILE.torn (FILE.torn2, FILE.torn3, ... when earlier copies are there: none is ever
  overwritten): the bytes after the last intact record may be worth a look, and a recovery
  that got something wrong can be undone. The copy is a hard link where the file system allows
  (no room needed: a disk that filled up is a common reason to recover), else a copy; it is
  made before the rewrite and removed again if the rewrite fails. A file that is complete
  already is left untouched.
- A file with no intact record at all (not MCAP, or cut inside its header) is a RecordingError.
"""

from __future__ import annotations

import itertools
import logging
import os
import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from dqpid.errors import RecordingError
from dqpid.mcap_writer import McapWriter
from dqpid.recording import part_path

log = logging.getLogger(__name__)

RECOVERED_METADATA = "dqpid.recovered"
# What a damaged tail can raise inside the mcap reader (short reads, bad CRCs, bad zstd frames,
# garbage lengths or strings).
DAMAGE = (McapError, ValueError, struct.error, EOFError, zstandard.ZstdError)


@dataclass(frozen=True)
class Recovery:
    """What `recover` did to one file."""

    path: Path  # the complete file written (or the source, if it was complete already)
    rewritten: bool  # False: the source was complete, nothing was written
    messages: int
    channels: int
    metadata: int
    attachments_skipped: int
    source_bytes: int
    lost_bytes: int  # bytes after the source's last intact record
    torn_copy: Path | None = None  # in place: where the torn original is kept

    def as_dict(self) -> dict[str, object]:
        return {"path": str(self.path), "messages": self.messages,
                "lost_bytes": self.lost_bytes, "source_bytes": self.source_bytes}


def is_complete(path: Path) -> bool:
    """Whether `path` opens with an indexed reader (magic, footer and summary intact)."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            return reader.get_summary() is not None
    except DAMAGE:
        return False


class _Copier:
    """Feeds the records of a stream into a writer, renumbering schemas and channels."""

    def __init__(self, writer: McapWriter) -> None:
        self.writer = writer
        self.schemas: dict[int, int] = {0: 0}  # source id -> written id (0: no schema)
        self.channels: dict[int, int] = {}
        self.messages = self.metadata = self.skipped = 0
        self.started = False

    def take(self, record: object) -> None:
        w = self.writer
        if isinstance(record, Header):
            w.start(profile=record.profile, library=record.library)
            self.started = True
        elif isinstance(record, Schema) and record.id not in self.schemas:
            self.schemas[record.id] = w.register_schema(record.name, record.encoding,
                                                        record.data)
        elif isinstance(record, Channel) and record.id not in self.channels:
            schema = self.schemas.get(record.schema_id)
            if schema is None:  # its schema record was lost: keep the messages, without it
                log.warning("channel %s names schema %d, which is not in the file",
                            record.topic, record.schema_id)
                schema = 0
            self.channels[record.id] = w.register_channel(record.topic, record.message_encoding,
                                                          schema, record.metadata)
        elif isinstance(record, Message) and record.channel_id in self.channels:
            w.add_message(self.channels[record.channel_id], record.log_time, record.data,
                          record.publish_time, record.sequence)
            self.messages += 1
        elif isinstance(record, Metadata):
            w.add_metadata(record.name, record.metadata)
            self.metadata += 1
        elif isinstance(record, Attachment):
            self.skipped += 1


def recover(path: str | Path, out: str | Path | None = None) -> Recovery:
    """Rewrite the torn MCAP `path` as a complete one at `out` (default: in place, keeping
    the torn original as `path`.torn, see `keep_torn`)."""
    src = Path(path)
    size = src.stat().st_size
    if out is None and is_complete(src):
        return Recovery(src, False, 0, 0, 0, 0, size, 0)
    dest = Path(out) if out is not None else src
    tmp = dest.with_name(f".{dest.name}.recovering")
    torn = keep_torn(src) if out is None else None
    replaced = False
    try:
        with open(src, "rb") as f, open(tmp, "wb") as o:
            copier = _Copier(McapWriter(o))
            good_end = _copy(src, f, size, copier)
            lost = size - good_end
            copier.writer.add_metadata(RECOVERED_METADATA, {
                "source_bytes": str(size), "lost_bytes": str(lost),
                "messages": str(copier.messages),
                **({"torn_copy": torn.name} if torn is not None else {})})
            copier.writer.finish()
            o.flush()
            os.fsync(o.fileno())
        os.replace(tmp, dest)
        replaced = True
    finally:
        tmp.unlink(missing_ok=True)
        if torn is not None and not replaced:  # the original is still in place: no copy needed
            torn.unlink(missing_ok=True)
    log.info("recovered %s into %s: %d messages, %d bytes lost", src, dest, copier.messages, lost)
    return Recovery(dest, True, copier.messages, len(copier.channels), copier.metadata,
                    copier.skipped, size, lost, torn)


TORN_SUFFIX = ".torn"


def keep_torn(src: Path) -> Path:
    """Keep `src` as it is at the first free name of FILE.torn, FILE.torn2, ...; that name.

    The name is taken atomically (a hard link, or a file created exclusively), so an earlier
    copy, or one another process is making, is never overwritten."""
    for n in itertools.count(1):
        torn = src.with_name(f"{src.name}{TORN_SUFFIX}{n if n > 1 else ''}")
        try:
            _link_or_copy(src, torn)
        except FileExistsError:
            continue
        return torn
    raise AssertionError("unreachable")


def _link_or_copy(src: Path, dest: Path) -> None:
    try:
        os.link(src, dest)
    except FileExistsError:
        raise
    except OSError:  # no hard links on this file system: copy the bytes
        _copy_exclusive(src, dest)


def _copy_exclusive(src: Path, dest: Path) -> None:
    """Copy `src` to `dest`, which must not exist (FileExistsError); fsynced, or removed."""
    with open(dest, "xb") as o:
        try:
            with open(src, "rb") as f:
                shutil.copyfileobj(f, o)
            o.flush()
            os.fsync(o.fileno())
        except BaseException:
            dest.unlink(missing_ok=True)
            raise


def _copy(src: Path, f: object, size: int, copier: _Copier) -> int:
    """Copy records until the end or the first damage; the end offset of the last intact one."""
    reader = StreamReader(f, validate_crcs=True, record_size_limit=max(size, 1))  # type: ignore[arg-type]
    records = iter(reader.records)
    good_end = 0
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except DAMAGE:
            break
        if not copier.started and not isinstance(record, Header):
            break
        copier.take(record)
        if isinstance(record, Footer):
            return size  # a complete file: nothing after it is lost
        good_end = f.tell()  # type: ignore[attr-defined]
    if not copier.started:
        raise RecordingError(f"{src}: no intact MCAP header: nothing to recover "
                             f"({size} bytes)")
    return good_end


def recover_parts(first: str | Path) -> list[Recovery]:
    """Recover in place every torn part of the recording `first` (run.mcap, run.part1.mcap,
    ...); what was rewritten. A part with nothing intact, or that cannot be rewritten (no room
    for the copy), is left as it is (and logged)."""
    done: list[Recovery] = []
    index = 0
    while (path := part_path(first, index)).is_file():
        index += 1
        try:
            if not is_complete(path):
                done.append(recover(path))
        except RecordingError as exc:
            log.warning("%s", exc)
        except OSError as exc:  # e.g. the disk that filled up and tore it has no room
            log.warning("%s: cannot recover it here: %s", path, exc.strerror or exc)
    return done
