"""The replay service: the fleet's shared experience replay memory (protocol §5).

Inputs: `replay/insert/<agent>` (ReplayInsert, subscription; the key must name the message's
source) and `replay/sample` (SampleRequest query, answered with one SampleReply). Output:
`replay/stats` (ReplayStats, every `--stats-interval-s` and once more on stop). Storage and
draws live in `store.py`, persistence in `segments.py`; this module only wires them to the bus.

Invariants:
- One loop does all the work, from ONE inbox: inserts are a streamed subscription (they wait in
  Zenoh's channel, no callback per insert), requests are pushed by the queryable's callback and
  wake the loop. An insert that arrived with or just before a request may be taken after it;
  the request's `min_seq` makes that harmless (next point).
- A request whose `min_seq` the store does not hold yet waits (at most `--defer-timeout-s`)
  and is answered right after the insert that satisfies it; at the deadline it is answered with
  what there is and counted as late.
- Anything rejected (undecodable, wrong type, non-finite, oversized, n larger than the scope's
  capacity, duplicate seq, source mismatch, too many sources) is counted by reason in
  `ctx.rejects` and published in ReplayStats; a rejected request gets an error reply (semantic)
  or is declined (undecodable), and the service goes on.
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
from dqpid.bus import Delivery, Inbox, PendingQuery, Publisher, QueryServer, Subscription
from dqpid.core.params import AgentParams
from dqpid.schemas.messages import (
    EncodedSampleReply,
    ReplayInsert,
    ReplayStats,
    SampleRequest,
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
    p.add_argument("--defer-timeout-s", type=positive_float, default=1.0,
                   help="longest a request waits for its min_seq before it is answered late (s); "
                        "keep it below the agents' --replay-timeout-s (2 s), so that a lost "
                        "insert costs the agent one late minibatch, not a skipped one")
    p.add_argument("--segment-bytes", type=positive_int, default=16 * 1024 * 1024,
                   help="start a new segment file past this size (bytes)")
    return p


def capacities(ctx: ServiceContext) -> tuple[int, int]:
    """(per source: the scenario's agent.replay_capacity, global: --capacity or the default)."""
    per_source = (ctx.scenario.agent if ctx.scenario is not None else AgentParams()).replay_capacity
    return per_source, int(ctx.args.capacity or max(DEFAULT_GLOBAL_CAPACITY, per_source))


@dataclass
class _Deferred:
    deadline: float
    pending: PendingQuery[SampleRequest]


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
    """The service loop's state: store, optional log, counters, deferred requests."""

    ctx: ServiceContext
    store: ReplayStore
    segments: SegmentLog | None
    stats_pub: Publisher
    recovered: int = 0
    inserted: int = 0
    served: int = 0
    late: int = 0
    deferred: list[_Deferred] = field(default_factory=list)
    _next_key: int = 0
    _warned_global: bool = False
    _insert_keys: dict[str, str] = field(default_factory=dict)

    def handle(self, item: Delivery[ReplayInsert] | PendingQuery[SampleRequest]) -> None:
        if isinstance(item, Delivery):
            if item.key != self.insert_key(item.message.source):
                # An insert in another agent's name: the key is what access control binds.
                self.ctx.rejects.add("source_mismatch")
                return
            self.insert(item.message)
            self.serve_ready()
        else:
            self.request(item)

    def insert_key(self, source: str) -> str:
        """The key `source` inserts on (built once per source: inserts are the hot path)."""
        key = self._insert_keys.get(source)
        if key is None:
            key = self._insert_keys[source] = topics.replay_insert(self.ctx.run, source)
        return key

    def insert(self, msg: ReplayInsert) -> None:
        for t in msg.transitions:
            if t.source != msg.source:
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

    def request(self, pending: PendingQuery[SampleRequest]) -> None:
        req = pending.message
        limit = self.store.per_source_capacity if req.scope == "own" else self.store.capacity
        if req.n > limit:
            self.ctx.rejects.add("n_too_large")
            reply_error(pending, f"n={req.n} exceeds the {req.scope!r} capacity {limit}")
            return
        if self.store.holds(req.learner_id, req.min_seq):
            self.answer(pending)
        else:
            deadline = time.monotonic() + self.ctx.args.defer_timeout_s
            self.deferred.append(_Deferred(deadline, pending))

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

    def serve_ready(self) -> None:
        """Answer the deferred requests whose min_seq has arrived (in arrival order)."""
        waiting = []
        for d in self.deferred:
            req = d.pending.message
            if self.store.holds(req.learner_id, req.min_seq):
                self.answer(d.pending)
            else:
                waiting.append(d)
        self.deferred = waiting

    def expire(self, now: float) -> None:
        """Answer the requests whose wait is over with what the store has (counted late)."""
        for d in [d for d in self.deferred if d.deadline <= now]:
            req = d.pending.message
            log.warning("%s: min_seq %d not here after %.1f s; answering with what there is",
                        req.learner_id, req.min_seq, self.ctx.args.defer_timeout_s)
            self.late += 1
            self.answer(d.pending)
        self.deferred = [d for d in self.deferred if d.deadline > now]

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
            waiting=len(self.deferred), late=self.late, rejected_by_reason=rejects,
        ))

    def shut_down(self) -> None:
        """Decline what still waits, make the log durable, publish the final stats."""
        for d in self.deferred:
            d.pending.decline()
        self.deferred = []
        if self.segments is not None:
            self.segments.close()
        self.publish_stats()
        self.ctx.counters.update(stored=len(self.store), inserted=self.inserted,
                                 served=self.served, recovered=self.recovered, late=self.late,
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
            server.handle(item)
        now = time.monotonic()
        server.expire(now)
        if now >= next_flush:
            server.flush()
            next_flush = now + args.flush_interval_s
        if now >= next_stats:
            server.publish_stats()
            next_stats = now + args.stats_interval_s


def body(ctx: ServiceContext) -> int:
    per_source, total = capacities(ctx)
    store = ReplayStore(per_source, total)
    data_dir: Path | None = ctx.args.data_dir
    segments = None
    recovered = 0
    if data_dir is not None:
        segments = SegmentLog(data_dir, ctx.run, segment_bytes=ctx.args.segment_bytes)
        recovered = recover(store, segments)
    inbox = Inbox()
    with Subscription(ctx.session, topics.replay_insert_all(ctx.run), ReplayInsert, inbox=inbox,
                      rejects=ctx.rejects, stream=True), \
            QueryServer(ctx.session, topics.replay_sample(ctx.run), SampleRequest, inbox=inbox,
                        rejects=ctx.rejects), \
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
