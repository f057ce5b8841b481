"""The logger service: records every message of a run into one MCAP recording (protocol §6).

Input: `dqpid/<run>/**`, one subscription the loop waits in (samples wait in Zenoh's channel
until the loop takes them, in bursts: no callback competes with the writer for the GIL, and an
idle logger sleeps in the channel's blocking receive instead of polling). Output: `<out>/run.mcap`
(and `run.part1.mcap`, ... with `--part-bytes`) via `dqpid.recording.McapRecorder`, which keeps
only the types the topic table allows on each key and adds a foxglove.PoseInFrame per
PlantState; and the counts, in the service's final Lifecycle ("stopped", detail JSON from
runtime.final_report: `counters` holds `written`, `dropped`, `written:<key under the run>` per
channel and `dropped:<reason>`; `rejected` the undecodable).

Invariants:
- Nothing that reached the subscription is lost: publishers use BLOCK, and a full channel
  (65536 samples) holds them back rather than dropping; on stop the loop drains it (and waits
  `--drain-s` of quiet for samples still in flight) before the recording is finished.
- Metadata: a recording starts with the run's RunMetadata. Until it arrives on `meta`, messages
  are kept in arrival order, for at most `--meta-wait-s` or `--meta-buffer` messages; then the
  recording starts with placeholder metadata (run id from --run, scenario text and seed from
  --scenario if given, scenario_name ending in "(placeholder: no RunMetadata received)"). A
  RunMetadata arriving later is still recorded on its `meta` channel.
- `maybe_flush()` runs every poll (0.05 s), so the file is durable and readable up to at most
  `--flush-interval-s` ago even when the run is idle; a kill -9 loses only that.
- `finish()` runs on every exit path (try/finally): stop signal, end of body, or an error.
- Never overwrites: a recording of the same run already in the output directory (a logger
  restarted after a crash) is continued in its next part file with its metadata, so `read_run`
  reads both as one run (the unfinished part up to its last flush, then the new part); any
  other file there (another run's, or unreadable) is moved to `<out>/previous-<wall ns>/`.
"""

from __future__ import annotations

import argparse
import json
import logging
import queue
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dqpid import topics
from dqpid.analysis.recording import RunRecording, read_run
from dqpid.argtypes import positive_float, positive_int
from dqpid.bus import Delivery, Inbox, Subscription
from dqpid.errors import RecordingError
from dqpid.recording import RECORDING_FILE, McapRecorder, part_path, software_versions
from dqpid.schemas.messages import MAX_TOML_CHARS, Lifecycle, RunMetadata
from dqpid.service_kinds import LOGGER_DRAIN_MAX_S
from dqpid.services.context import ServiceContext
from dqpid.services.runtime import (
    common_parser,
    run_service,
)

log = logging.getLogger("dqpid.services.logger")

NAME = "logger"
POLL_S = 0.05
PLACEHOLDER = "(placeholder: no RunMetadata received)"
_COUNTS_BUDGET = 3000  # characters of per-channel counts in the final Lifecycle (max 4096)


def build_parser() -> argparse.ArgumentParser:
    p = common_parser(NAME, "Record every message of a DQPID run into MCAP.")
    p.add_argument("--out", type=Path, required=True,
                   help=f"directory; writes DIR/{RECORDING_FILE}")
    p.add_argument("--part-bytes", type=positive_int, default=None,
                   help="continue in run.part1.mcap, ... once a part is this large (bytes)")
    p.add_argument("--flush-interval-s", type=positive_float, default=1.0,
                   help="make the file durable and readable at least this often (s)")
    p.add_argument("--meta-wait-s", type=positive_float, default=10.0,
                   help="wait this long for RunMetadata before starting with a placeholder (s)")
    p.add_argument("--meta-buffer", type=positive_int, default=100_000,
                   help="messages kept while waiting for RunMetadata")
    p.add_argument("--drain-s", type=positive_float, default=0.2,
                   help="on stop, record until the inbox has been quiet this long (s)")
    p.add_argument("--drain-max-s", type=positive_float, default=LOGGER_DRAIN_MAX_S,
                   help="... but at most this long (s; the supervisor's SIGTERM grace for a "
                        "hung logger allows this plus its finish)")
    return p


def placeholder_metadata(ctx: ServiceContext) -> RunMetadata:
    """What the recording starts with if the run's RunMetadata never came."""
    scenario = ctx.scenario
    toml = ctx.args.scenario.read_text(encoding="utf-8")[:MAX_TOML_CHARS] if scenario else ""
    name = f"{scenario.name} {PLACEHOLDER}" if scenario else PLACEHOLDER
    return RunMetadata(run_id=ctx.run, scenario_toml=toml, seed=scenario.seed if scenario else 0,
                       scenario_name=name, versions=software_versions(), wall_t_ns=time.time_ns())


def earlier_recording(path: Path, run: str) -> RunRecording | None:
    """This run's recording already at `path`, to continue; anything else is set aside."""
    if not path.exists():
        return None
    try:
        found = read_run(path)
    except RecordingError as exc:
        log.warning("%s", exc)
    else:
        if found.metadata.run_id == run:
            log.warning("continuing run %s's recording (%d messages in %d parts) in part %d",
                        run, sum(found.counts.values()), len(found.parts), len(found.parts))
            return found
    set_aside(path)
    return None


def set_aside(path: Path) -> Path:
    """Move an existing recording (and its parts) out of the way; where it went."""
    dest = path.parent / f"previous-{time.time_ns()}"
    dest.mkdir()
    index = 0
    while part_path(path, index).exists():
        shutil.move(part_path(path, index), dest / part_path(path, index).name)
        index += 1
    log.warning("an earlier recording was in %s: moved to %s", path.parent, dest)
    return dest


@dataclass
class RunLogger:
    """Buffers until the metadata is known, then writes everything into the recorder."""

    path: Path
    run: str
    placeholder: Callable[[], RunMetadata]
    args: argparse.Namespace
    first_part: int = 0
    recorder: McapRecorder | None = None
    pending: list[Delivery[Any]] = field(default_factory=list)
    started: float = field(default_factory=time.monotonic)

    def handle(self, d: Delivery[Any]) -> None:
        if self.recorder is not None:
            self.recorder.write(d.key, d.message, log_time_ns=d.received_wall_ns,
                                 checked=True)
            return
        self.pending.append(d)
        if d.key == topics.meta(self.run) and isinstance(d.message, RunMetadata):
            self.open(d.message)
        elif len(self.pending) >= self.args.meta_buffer:
            log.warning("%d messages and no RunMetadata yet: starting with a placeholder",
                        len(self.pending))
            self.open(self.placeholder())

    def tick(self, now: float) -> None:
        if self.recorder is not None:
            self.recorder.maybe_flush()
        elif now - self.started >= self.args.meta_wait_s:
            log.warning("no RunMetadata after %.1f s: starting with a placeholder",
                        self.args.meta_wait_s)
            self.open(self.placeholder())

    def open(self, meta: RunMetadata) -> None:
        if meta.run_id != self.run:
            log.warning("RunMetadata names run %r, this logger records %r (pose keys follow "
                        "the metadata)", meta.run_id, self.run)
        self.recorder = McapRecorder(self.path, meta, flush_interval_s=self.args.flush_interval_s,
                                     part_bytes=self.args.part_bytes, first_part=self.first_part)
        for d in self.pending:
            self.recorder.write(d.key, d.message, log_time_ns=d.received_wall_ns,
                                 checked=True)
        self.pending.clear()
        self.recorder.flush()  # the metadata and the buffered messages are readable at once

    def finish(self) -> McapRecorder:
        if self.recorder is None:
            self.open(self.placeholder())
        assert self.recorder is not None
        self.recorder.finish()
        return self.recorder


def loop(logger: RunLogger, inbox: Inbox, ctx: ServiceContext) -> None:
    while not ctx.stop.is_set():
        ctx.beat()
        try:
            item = inbox.get(timeout=POLL_S)
        except queue.Empty:
            item = None
        if item is not None:
            logger.handle(item)
        logger.tick(time.monotonic())


def drain(logger: RunLogger, inbox: Inbox, quiet_s: float, max_s: float) -> int:
    """Record what is queued or still arriving until `quiet_s` pass without a sample, for at
    most `max_s` (a bus still busy, e.g. a hung logger killed while the run goes on, must
    not hold up the exit past the supervisor's SIGTERM grace)."""
    drained = 0
    deadline = time.monotonic() + max_s
    while time.monotonic() < deadline:
        try:
            logger.handle(inbox.get(timeout=quiet_s))
        except queue.Empty:
            break
        drained += 1
    return drained


def report(ctx: ServiceContext, recorder: McapRecorder) -> None:
    """Log the counts and put them into ctx.counters for the final Lifecycle."""
    written, dropped = recorder.counts, recorder.dropped
    log.info("wrote %d messages on %d channels to %s; dropped %s; rejected at the edge %s",
             sum(written.values()), len(written), recorder.path,
             json.dumps(dropped, sort_keys=True) if dropped else "none",
             json.dumps(ctx.rejects.snapshot(), sort_keys=True) if ctx.rejects.total() else "none")
    log.info("messages per channel: %s", ", ".join(
        f"{topics.relative(topic, ctx.run)} {n}" for topic, n in sorted(written.items())))
    ctx.counters["written"] = sum(written.values())
    ctx.counters["dropped"] = sum(dropped.values())
    ctx.counters.update({f"dropped:{k}": v for k, v in dropped.items()})
    budget = _COUNTS_BUDGET
    for topic, n in sorted(written.items()):
        entry = f"written:{topics.relative(topic, ctx.run)}"
        budget -= len(entry) + 12
        if budget < 0:
            ctx.counters["channels_not_listed"] = ctx.counters.get("channels_not_listed", 0) + 1
            continue
        ctx.counters[entry] = n


def body(ctx: ServiceContext) -> int:
    """Record until stopped; a disk that refuses the recording (full, read-only) fails the
    service with one line naming the folder (what the supervisor then reports)."""
    try:
        return record(ctx, started_ns=time.time_ns())  # just after "starting" went out
    except OSError as exc:
        raise RecordingError(f"cannot write the recording in {ctx.args.out}: "
                             f"{exc.strerror or exc}") from None


def record(ctx: ServiceContext, started_ns: int) -> int:
    out: Path = ctx.args.out
    out.mkdir(parents=True, exist_ok=True)
    path = out / RECORDING_FILE
    earlier = earlier_recording(path, ctx.run)
    logger = RunLogger(path, ctx.run, lambda: placeholder_metadata(ctx), ctx.args,
                       first_part=len(earlier.parts) if earlier else 0)
    if earlier is not None:
        logger.open(earlier.metadata)  # the run's RunMetadata is not published again
    inbox = Inbox()
    with Subscription(ctx.session, topics.everything(ctx.run), None, inbox=inbox,
                      rejects=ctx.rejects, wait=True):
        # Its own "starting" went out before it subscribed: recorded as it was sent.
        own = topics.lifecycle(ctx.run, NAME, ctx.id)
        logger.handle(Delivery(own, Lifecycle(service=NAME, id=ctx.id, state="starting",
                                              wall_t_ns=started_ns), started_ns))
        ctx.lifecycle("ready", f"recording to {path}")
        log.info("recording run %s to %s", ctx.run, path)
        try:
            loop(logger, inbox, ctx)
            t0 = time.monotonic()
            drained = drain(logger, inbox, ctx.args.drain_s, ctx.args.drain_max_s)
            ctx.counters["drain_ms"] = round((time.monotonic() - t0) * 1000)
            log.info("stopping: drained %d messages in %d ms", drained, ctx.counters["drain_ms"])
        finally:
            t1 = time.monotonic()
            recorder = logger.finish()
            ctx.counters["finish_ms"] = round((time.monotonic() - t1) * 1000)
            report(ctx, recorder)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(NAME, build_parser(), body, argv)
