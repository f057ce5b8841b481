"""Replay memory: the replay service process over Zenoh vs the agent's in-process ReplayBuffer.

Service: the real `dqpid.services.replay` process, persisting to a segment log as in a run.
Transitions reach it inside SampleRequests (`store`), as an agent's do. The store phase sends
them in requests of `STORE_BATCH` that draw nothing (n = 0), one after another, so the rate
counts stored transitions. Then `samples` minibatch requests (n = 32, scope "own") are timed one
at a time with `bus.request`. Then what an agent does each step, timed as one: one request that
stores that step's transition and draws the minibatch (one round trip), with a 2 ms pause
between steps as an agent's own work would leave.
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
    Subscription,
    free_tcp_port,
    loopback,
    open_session,
    request,
    zenoh_config,
)
from dqpid.core.params import AgentParams
from dqpid.core.replay import ReplayBuffer
from dqpid.errors import BusError
from dqpid.schemas.messages import (
    Lifecycle,
    SampleReply,
    SampleRequest,
    Transition,
    encode_message,
)

MINIBATCH = AgentParams().minibatch
CAPACITY = AgentParams().replay_capacity
QUERY_TIMEOUT_S = 120.0
STEP_PAUSE_S = 0.002  # between an agent's steps in the insert-then-sample timing


STORE_BATCH = 256  # transitions per request in the store phase


def _sample_request(seed: int, store: tuple[Transition, ...] = (), n: int = MINIBATCH
                    ) -> SampleRequest:
    return SampleRequest(learner_id=SOURCE, n=n, seed=seed, scope="own", store=store)


def bench_replay_service(inserts: int, samples: int, workdir: Path) -> dict[str, float]:
    """Stored transitions per s and sample latency percentiles (ms) of the replay process."""
    run = f"bench-replay-{os.getpid()}"
    hub, own = free_tcp_port(), free_tcp_port()
    log = workdir / "logs" / "replay.log"
    key = topics.replay_sample(run, SOURCE)
    transitions = wire_transitions(inserts + samples)  # then `samples` agent steps
    batches = [tuple(transitions[i:min(i + STORE_BATCH, inserts)])
               for i in range(0, inserts, STORE_BATCH)]
    with open_session(zenoh_config("peer", [loopback(hub)])) as session, \
            Subscription(session, topics.lifecycle_all(run), Lifecycle) as life:
        proc = spawn("dqpid.services.replay",
                     ["--run", run, "--id", "replay0", "--listen", loopback(own), "--connect",
                      loopback(hub), "--data-dir", str(workdir / "replay-data"),
                      "--log-level", "WARNING"], log)
        try:
            wait_lifecycle(life, "replay", "ready", proc, log)
            _wait_answering(session, key, proc, log)
            t0 = time.perf_counter()
            for batch in batches:
                reply = request(session, key, _sample_request(0, batch, n=0), SampleReply,
                                timeout_s=QUERY_TIMEOUT_S)
            insert_s = time.perf_counter() - t0
            if reply.stored != min(inserts, CAPACITY):
                raise BenchError(f"replay holds {reply.stored} transitions after {inserts} "
                                 f"stored, expected {min(inserts, CAPACITY)}")
            latencies = _time_samples(session, key, samples)
            after_insert = _time_insert_then_sample(session, key, transitions[inserts:])
        finally:
            stop(proc)
    return {"inserts_per_s": rate(inserts, insert_s), "sample_p50_ms": percentile(latencies, 50),
            "sample_p99_ms": percentile(latencies, 99),
            "after_insert_p50_ms": percentile(after_insert, 50),
            "after_insert_p99_ms": percentile(after_insert, 99)}


def _wait_answering(session: zenoh.Session, key: str, proc: object, log: Path) -> None:
    deadline = time.monotonic() + 20.0
    while True:
        try:
            request(session, key, _sample_request(0, n=0), SampleReply, timeout_s=1.0)
            return
        except BusError as exc:
            if time.monotonic() > deadline:
                raise BenchError(f"the replay service never answered ({exc}):\n"
                                 f"{log_tail(log)}") from None
            time.sleep(0.05)


def _time_samples(session: zenoh.Session, key: str, samples: int) -> list[float]:
    out = []
    for i in range(samples):
        t0 = time.perf_counter_ns()
        reply = request(session, key, _sample_request(i + 1), SampleReply,
                        timeout_s=QUERY_TIMEOUT_S)
        out.append((time.perf_counter_ns() - t0) / 1e6)
        if len(reply.transitions) != MINIBATCH:
            raise BenchError(f"a minibatch of {len(reply.transitions)}, expected {MINIBATCH}")
    return out


def _time_insert_then_sample(session: zenoh.Session, key: str,
                             transitions: list[Transition]) -> list[float]:
    out = []
    for t in transitions:
        time.sleep(STEP_PAUSE_S)
        t0 = time.perf_counter_ns()
        reply = request(session, key, _sample_request(t.seq, (t,)), SampleReply,
                        timeout_s=QUERY_TIMEOUT_S)
        out.append((time.perf_counter_ns() - t0) / 1e6)
        if len(reply.transitions) != MINIBATCH:
            raise BenchError(f"a minibatch of {len(reply.transitions)}, expected {MINIBATCH}")
    return out


def bench_replay_floor(samples: int, workdir: Path) -> dict[str, float]:
    """Latency percentiles (ms) of the same request to a bare zenoh-python queryable."""
    run = f"bench-replay-raw-{os.getpid()}"
    hub, own = free_tcp_port(), free_tcp_port()
    key = topics.replay_sample(run, SOURCE)
    log = workdir / "logs" / "zenoh-raw-query.log"
    data = encode_message(_sample_request(0))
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
