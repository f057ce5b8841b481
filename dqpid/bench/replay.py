"""Replay memory: the replay service process over Zenoh vs the agent's in-process ReplayBuffer.

Service: the real `dqpid.services.replay` process, persisting to a segment log as in a run.
Inserts are one-transition ReplayInserts (what an agent publishes per step), published as fast
as BLOCK allows; the insert phase ends when a SampleRequest with `min_seq` = the last seq is
answered (the service defers it until that insert is stored, protocol §5), so the rate counts
stored transitions, not sent ones. Then `samples` minibatch requests (n = 32, scope "own", the
newest seq already held) are timed one at a time with `bus.request`. Then what an agent does
each step, timed as one: publish one insert and at once request a minibatch whose `min_seq` is
that insert (the request usually arrives first and waits for it), with a 2 ms pause between
steps as an agent's own work would leave.
Floor: the same request to a bare zenoh-python queryable (`zenoh_raw_query`) that answers with
the bytes of a minibatch reply prepared once; the querier takes the reply's bytes undecoded.
In-process: `dqpid.core.replay.ReplayBuffer` fed the same transitions, and its `sample`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import zenoh

from dqpid import topics
from dqpid.bench import zenoh_raw_query
from dqpid.bench.procs import BenchError, log_tail, spawn, stop, wait_lifecycle
from dqpid.bench.samples import SOURCE, core_transitions, wire_transitions
from dqpid.bench.stats import percentile, rate
from dqpid.bus import (
    Publisher,
    Subscription,
    free_tcp_port,
    loopback,
    open_session,
    request,
    zenoh_config,
)
from dqpid.core.params import AgentParams
from dqpid.core.replay import ReplayBuffer
from dqpid.schemas.messages import (
    Lifecycle,
    ReplayInsert,
    SampleReply,
    SampleRequest,
    Transition,
    encode_message,
)

MINIBATCH = AgentParams().minibatch
CAPACITY = AgentParams().replay_capacity
QUERY_TIMEOUT_S = 120.0
STEP_PAUSE_S = 0.002  # between an agent's steps in the insert-then-sample timing


def _sample_request(seed: int, min_seq: int) -> SampleRequest:
    return SampleRequest(learner_id=SOURCE, n=MINIBATCH, seed=seed, scope="own", min_seq=min_seq)


def bench_replay_service(inserts: int, samples: int, workdir: Path) -> dict[str, float]:
    """inserts/s and sample latency percentiles (ms) of the replay service process."""
    run = f"bench-replay-{os.getpid()}"
    hub, own = free_tcp_port(), free_tcp_port()
    log = workdir / "logs" / "replay.log"
    transitions = wire_transitions(inserts + samples)  # then `samples` agent steps
    batches = [ReplayInsert(source=SOURCE, transitions=(t,)) for t in transitions[:inserts]]
    with open_session(zenoh_config("peer", [loopback(hub)])) as session, \
            Subscription(session, topics.lifecycle_all(run), Lifecycle) as life, \
            Publisher(session, topics.replay_insert(run, SOURCE)) as pub:
        proc = spawn("dqpid.services.replay",
                     ["--run", run, "--id", "replay0", "--listen", loopback(own), "--connect",
                      loopback(hub), "--data-dir", str(workdir / "replay-data"),
                      "--defer-timeout-s", str(QUERY_TIMEOUT_S), "--log-level", "WARNING"], log)
        try:
            wait_lifecycle(life, "replay", "ready", proc, log)
            if not pub.wait_matched(10.0):
                raise BenchError(f"the replay service never subscribed:\n{log_tail(log)}")
            t0 = time.perf_counter()
            for b in batches:
                pub.put(b)
            reply = request(session, topics.replay_sample(run), _sample_request(0, inserts - 1),
                            SampleReply, timeout_s=QUERY_TIMEOUT_S)
            insert_s = time.perf_counter() - t0
            if reply.stored != min(inserts, CAPACITY):
                raise BenchError(f"replay holds {reply.stored} transitions after {inserts} "
                                 f"inserts, expected {min(inserts, CAPACITY)}")
            latencies = _time_samples(session, run, samples, inserts - 1)
            after_insert = _time_insert_then_sample(session, pub, run, transitions[inserts:])
        finally:
            stop(proc)
    return {"inserts_per_s": rate(inserts, insert_s), "sample_p50_ms": percentile(latencies, 50),
            "sample_p99_ms": percentile(latencies, 99),
            "after_insert_p50_ms": percentile(after_insert, 50),
            "after_insert_p99_ms": percentile(after_insert, 99)}


def _time_samples(session: zenoh.Session, run: str, samples: int, min_seq: int) -> list[float]:
    out = []
    for i in range(samples):
        t0 = time.perf_counter_ns()
        reply = request(session, topics.replay_sample(run),
                        _sample_request(i + 1, min_seq), SampleReply, timeout_s=QUERY_TIMEOUT_S)
        out.append((time.perf_counter_ns() - t0) / 1e6)
        if len(reply.transitions) != MINIBATCH:
            raise BenchError(f"a minibatch of {len(reply.transitions)}, expected {MINIBATCH}")
    return out


def _time_insert_then_sample(session: zenoh.Session, pub: Publisher, run: str,
                             transitions: list[Transition]) -> list[float]:
    out = []
    for t in transitions:
        time.sleep(STEP_PAUSE_S)
        t0 = time.perf_counter_ns()
        pub.put(ReplayInsert(source=SOURCE, transitions=(t,)))
        reply = request(session, topics.replay_sample(run), _sample_request(t.seq, t.seq),
                        SampleReply, timeout_s=QUERY_TIMEOUT_S)
        out.append((time.perf_counter_ns() - t0) / 1e6)
        if len(reply.transitions) != MINIBATCH:
            raise BenchError(f"a minibatch of {len(reply.transitions)}, expected {MINIBATCH}")
    return out


def bench_replay_floor(samples: int, workdir: Path) -> dict[str, float]:
    """Latency percentiles (ms) of the same request to a bare zenoh-python queryable."""
    run = f"bench-replay-raw-{os.getpid()}"
    hub, own = free_tcp_port(), free_tcp_port()
    key = topics.replay_sample(run)
    log = workdir / "logs" / "zenoh-raw-query.log"
    data = encode_message(_sample_request(0, -1))
    size = len(zenoh_raw_query.reply_bytes(MINIBATCH))
    with open_session(zenoh_config("peer", [loopback(hub)])) as session:
        proc = spawn("dqpid.bench.zenoh_raw_query",
                     ["--listen", loopback(own), "--connect", loopback(hub), "--key", key], log)
        try:
            deadline = time.monotonic() + 20.0
            while _raw_get(session, key, data, 0.5) is None:
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise BenchError(f"the raw queryable never answered:\n{log_tail(log)}")
            out = []
            for _ in range(samples):
                t0 = time.perf_counter_ns()
                got = _raw_get(session, key, data, QUERY_TIMEOUT_S)
                out.append((time.perf_counter_ns() - t0) / 1e6)
                if got is None or len(got) != size:
                    raise BenchError(f"the raw queryable answered {got and len(got)} bytes, "
                                     f"expected {size}")
            _raw_get(session, key, zenoh_raw_query.STOP, QUERY_TIMEOUT_S)
        finally:
            stop(proc)
    return {"floor_sample_p50_ms": percentile(out, 50), "floor_sample_p99_ms": percentile(out, 99)}


def _raw_get(session: zenoh.Session, key: str, payload: bytes, timeout_s: float) -> bytes | None:
    """The first reply's bytes (None: none in time), as bus.request gets it but undecoded."""
    for reply in session.get(key, payload=payload, timeout=timeout_s,
                             congestion_control=zenoh.CongestionControl.BLOCK):
        if reply.ok is not None:
            data: bytes = reply.ok.payload.to_bytes()
            return data
    return None


def bench_replay_inprocess(inserts: int, samples: int) -> dict[str, float]:
    """The same inserts and draws on the agent's own buffer."""
    transitions = core_transitions(inserts)
    buf: ReplayBuffer[object] = ReplayBuffer(CAPACITY)
    t0 = time.perf_counter()
    for t in transitions:
        buf.append(t)
    insert_s = time.perf_counter() - t0
    latencies = []
    for i in range(samples):
        t1 = time.perf_counter_ns()
        buf.sample(MINIBATCH, i + 1, False)
        latencies.append((time.perf_counter_ns() - t1) / 1e6)
    return {"inprocess_inserts_per_s": rate(inserts, insert_s),
            "inprocess_sample_p50_ms": percentile(latencies, 50),
            "inprocess_sample_p99_ms": percentile(latencies, 99)}


def bench_replay(inserts: int, samples: int, workdir: Path) -> dict[str, float]:
    result = bench_replay_service(inserts, samples, workdir)
    result.update(bench_replay_floor(samples, workdir))
    result.update(bench_replay_inprocess(inserts, samples))
    result["insert_ratio"] = result["inserts_per_s"] / result["inprocess_inserts_per_s"]
    result["inserts"] = float(inserts)
    result["samples"] = float(samples)
    return result
