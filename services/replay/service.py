"""The replay service: the fleet's shared experience replay memory (protocol §5).

Input: `replay/sample/<agent>` (SampleRequest queries, each answered with one SampleReply): a
request stores the agent's new transitions (`store`), then draws its minibatch from the memory
that holds them, so a learner needs one round trip per learning step and never waits for an
insert to land. Output: `replay/stats` (ReplayStats, every `--stats-interval-s` and once more on
stop). Storage and draws live in `store.py`, persistence in `segments.py`; this module only
wires them to the bus.

Invariants:
- One loop does all the work: the queryable's callback only enqueues, requests are handled in
  arrival order.
- A request is answered only in the name its key gives: a key whose agent is not the request's
  `learner_id`, or a stored transition whose source is not it, is refused as "source_mismatch"
  (the key is what access control binds to a learner's user).
- Anything rejected (undecodable, wrong type, non-finite, oversized, n larger than the scope's
  capacity, duplicate seq, a seq beyond the run's steps or far past the learner's newest,
  source mismatch, too many sources) is counted by reason in
  `ctx.rejects` and published in ReplayStats; a rejected request gets an error reply (semantic)
  or is declined (undecodable), and the service goes on. A refused transition in an otherwise
  good request is counted and the draw still answered.
- With `--data-dir`, every stored transition is appended to the run's segment log, fsynced at
  least every `--flush-interval-s` and on stop; on start everything good is recovered before the
  service reports ready ("recovered N transitions").
"""

from __future__ import annotations

import argparse
import logging
import queue
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from dqpid import topics
from dqpid.argtypes import positive_float, positive_int
from dqpid.bus import Inbox, PendingQuery, Publisher, QueryServer
from dqpid.core.params import AgentParams
from dqpid.schemas.messages import (
    EncodedSampleReply,
    ReplayStats,
    SampleRequest,
    Transition,
    encode_message,
)
from dqpid.services.context import ServiceContext
from dqpid.services.replay.segments import SegmentLog
from dqpid.services.replay.store import ReplayStore
from dqpid.services.runtime import common_parser, run_service

log = logging.getLogger("dqpid.services.replay")

NAME = "replay"
POLL_S = 0.05
DEFAULT_GLOBAL_CAPACITY = 200_000


def build_parser() -> argparse.ArgumentParser:
    p = common_parser(NAME, "Shared experience replay memory of a DQPID run.")
    p.add_argument("--data-dir", type=Path, default=None,
                   help="persist to segment files here and recover them on start "
                        "(default: memory only)")
    p.add_argument("--capacity", type=positive_int, default=None,
                   help=f"global bound on stored transitions (default: max("
                        f"{DEFAULT_GLOBAL_CAPACITY}, per-source capacity))")
    p.add_argument("--flush-interval-s", type=positive_float, default=1.0,
                   help="fsync the segment log at least this often (s)")
    p.add_argument("--stats-interval-s", type=positive_float, default=1.0,
                   help="publish ReplayStats this often (wall s)")
    p.add_argument("--segment-bytes", type=positive_int, default=16 * 1024 * 1024,
                   help="start a new segment file past this size (bytes)")
    return p


def capacities(ctx: ServiceContext) -> tuple[int, int]:
    """(per source: the scenario's agent.replay_capacity, global: --capacity or the default)."""
    per_source = (ctx.scenario.agent if ctx.scenario is not None else AgentParams()).replay_capacity
    return per_source, int(ctx.args.capacity or max(DEFAULT_GLOBAL_CAPACITY, per_source))


def reply_error(pending: PendingQuery[Any], detail: str) -> None:
    """An error reply (the querier's bus.request reports it), then finalize the query."""
    try:
        pending.query.reply_err(detail.encode())
    except zenoh.ZError as exc:
        log.warning("error reply failed: %s", exc)
    finally:
        pending.decline()


@dataclass
class ReplayServer:
    """The service loop's state: store, optional log, counters."""

    ctx: ServiceContext
    store: ReplayStore
    segments: SegmentLog | None
    stats_pub: Publisher
    recovered: int = 0
    inserted: int = 0
    served: int = 0
    _next_key: int = 0
    _warned_global: bool = False
    _sample_keys: dict[str, str] = field(default_factory=dict)

    def sample_key(self, learner: str) -> str:
        """The key `learner` queries on (built once per learner: requests are the hot path)."""
        key = self._sample_keys.get(learner)
        if key is None:
            key = self._sample_keys[learner] = topics.replay_sample(self.ctx.run, learner)
        return key

    def request(self, pending: PendingQuery[SampleRequest]) -> None:
        req = pending.message
        if pending.reply_key != self.sample_key(req.learner_id):
            self.ctx.rejects.add("source_mismatch")  # a request in another learner's name
            reply_error(pending, f"learner {req.learner_id!r} must query on its own key "
                                 f"{self.sample_key(req.learner_id)}")
            return
        limit = self.store.per_source_capacity if req.scope == "own" else self.store.capacity
        if req.n > limit:
            self.ctx.rejects.add("n_too_large")
            reply_error(pending, f"n={req.n} exceeds the {req.scope!r} capacity {limit}")
            return
        self.insert(req.learner_id, req.store)
        self.answer(pending)

    def insert(self, source: str, transitions: tuple[Transition, ...]) -> None:
        for t in transitions:
            if t.source != source:
                self.ctx.rejects.add("source_mismatch")
                continue
            key = self.segments.next_ordinal if self.segments else self._next_key
            encoded = encode_message(t)  # once, for the store and the log
            reason = self.store.add(t, key, encoded)
            if reason is not None:
                self.ctx.rejects.add(reason)
                continue
            if self.segments is not None:
                self.segments.append(t, encoded)
            self._next_key = key + 1
            self.inserted += 1
        if self.store.global_evictions and not self._warned_global:
            self._warned_global = True
            log.warning("the global bound (%d) evicts now: scope 'own' draws no longer match "
                        "the agents' local buffers", self.store.capacity)

    def answer(self, pending: PendingQuery[SampleRequest]) -> None:
        req = pending.message
        batch = self.store.sample_encoded(req.learner_id, req.n, req.seed, req.scope, req.cer)
        try:
            pending.reply(EncodedSampleReply(learner_id=req.learner_id, transitions=tuple(batch),
                                             stored=len(self.store)))
        except zenoh.ZError as exc:  # the querier's side is gone; the memory is unaffected
            log.warning("%s: reply failed: %s", req.learner_id, exc)
            self.ctx.rejects.add("reply_failed")
            return
        self.served += len(batch)

    def flush(self) -> None:
        if self.segments is not None:
            self.segments.sync()
            self.segments.release(self.store.oldest_key())

    def persisted(self) -> int:
        if self.segments is None:
            return 0
        return self.recovered + self.inserted - (self.segments.next_ordinal
                                                 - self.segments.durable)

    def publish_stats(self) -> None:
        rejects = self.ctx.rejects.snapshot()
        self.stats_pub.put(ReplayStats(
            stored=len(self.store), capacity=self.store.capacity, inserted=self.inserted,
            served=self.served, rejected=sum(rejects.values()), per_source=self.store.per_source(),
            wall_t_ns=time.time_ns(), recovered=self.recovered, persisted=self.persisted(),
            rejected_by_reason=rejects,
        ))

    def shut_down(self) -> None:
        """Make the log durable, publish the final stats."""
        if self.segments is not None:
            self.segments.close()
        self.publish_stats()
        self.ctx.counters.update(stored=len(self.store), inserted=self.inserted,
                                 served=self.served, recovered=self.recovered,
                                 persisted=self.persisted())


def recover(store: ReplayStore, segments: SegmentLog) -> int:
    """Load every good record into the store; the number recovered (also logged)."""
    found = segments.recover()
    for line in found.messages:
        log.warning("%s", line)
    stored = sum(store.add(t, key) is None for key, t in found.records)
    log.info("recovered %d transitions from %s (%d bytes of damaged tail cut, %d undecodable "
             "records skipped; %d stored after eviction)", len(found.records),
             segments.directory, found.truncated_bytes, found.undecodable, stored)
    return len(found.records)


def loop(server: ReplayServer, inbox: Inbox) -> None:
    args = server.ctx.args
    next_flush = next_stats = time.monotonic()
    while not server.ctx.stop.is_set():
        server.ctx.beat()
        try:
            item = inbox.get(timeout=POLL_S)
        except queue.Empty:
            item = None
        if item is not None:
            server.request(item)
        now = time.monotonic()
        if now >= next_flush:
            server.flush()
            next_flush = now + args.flush_interval_s
        if now >= next_stats:
            server.publish_stats()
            next_stats = now + args.stats_interval_s


def body(ctx: ServiceContext) -> int:
    per_source, total = capacities(ctx)
    store = ReplayStore(per_source, total,
                        max_seq=ctx.scenario.steps if ctx.scenario is not None else None)
    data_dir: Path | None = ctx.args.data_dir
    segments = None
    recovered = 0
    if data_dir is not None:
        segments = SegmentLog(data_dir, ctx.run, segment_bytes=ctx.args.segment_bytes)
        recovered = recover(store, segments)
    inbox = Inbox()
    with QueryServer(ctx.session, topics.replay_sample_all(ctx.run), SampleRequest, inbox=inbox,
                     rejects=ctx.rejects, seal=ctx.seal), \
            Publisher(ctx.session, topics.replay_stats(ctx.run)) as stats_pub:
        server = ReplayServer(ctx, store, segments, stats_pub, recovered=recovered)
        log.info("ready: capacity %d per source, %d in all; %s", per_source, total,
                 f"persisting to {data_dir}" if data_dir else "memory only")
        ctx.lifecycle("ready", f"recovered {recovered} transitions")
        try:
            loop(server, inbox)
        finally:
            server.shut_down()
        log.info("stopping: %d stored, %d inserted, %d served, rejected %s", len(store),
                 server.inserted, server.served, ctx.rejects.snapshot())
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(NAME, build_parser(), body, argv)
