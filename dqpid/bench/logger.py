"""Recording: the logger service receiving PlantState over Zenoh vs the mcap library directly.

Service: the real `dqpid.services.logger` process. This process publishes RunMetadata, then
`count` PlantStates (BLOCK, as the plant does) on `plant/plant0/state`; the logger decodes each
one, writes it and its foxglove pose into MCAP (zstd chunks, flushed every second). The logger
has no acknowledgement, so the end of its work is read from its main thread's CPU clock
(/proc/<pid>/schedstat, ns): the last 20 ms poll in which that loop still used more than 10 % of
a core (an idle loop's wake-ups use far less). Then it is stopped and
its final counts must show every PlantState written (a loss is an error, not a figure).
Recorder: `dqpid.recording.McapRecorder` fed the same messages in this process (no Zenoh), as
the logger calls it (`checked`: the bus edge validated them).
Raw: the mcap `Writer` writing the same two records per PlantState (msgspec JSON of the state
and of its pose, same chunk size and compression): the reference the targets use.
Writers: DQPID's own MCAP writer and foxglove-sdk's, each alone writing the same records with
the recorder's flush once a second (`writers.py`), by wall and by CPU time.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from dqpid import topics
from dqpid.bench.procs import (
    BenchError,
    log_tail,
    main_thread_cpu_ns,
    spawn,
    stop,
    wait_lifecycle,
)
from dqpid.bench.samples import PLANT, plant_states
from dqpid.bench.stats import rate
from dqpid.bench.writers import bench_writers
from dqpid.bus import Publisher, Subscription, free_tcp_port, loopback, open_session, zenoh_config
from dqpid.recording import McapRecorder
from dqpid.schemas.foxglove import POSE_IN_FRAME, POSE_IN_FRAME_SCHEMA, pose_from_state
from dqpid.schemas.messages import (
    Lifecycle,
    PlantState,
    RunMetadata,
    json_schema_for,
    to_json_bytes,
)

IDLE_POLLS = 5  # consecutive quiet polls: the logger's loop has gone idle
POLL_S = 0.02
BUSY_NS = 2_000_000  # main-thread CPU per poll above which the loop is still writing (10 %)
CHUNK_SIZE = 1024 * 1024  # McapRecorder's default


def _metadata(run: str) -> RunMetadata:
    return RunMetadata(run_id=run, scenario_toml="", seed=0, scenario_name="bench",
                       wall_t_ns=time.time_ns())


def _wait_idle(proc: subprocess.Popen[bytes], timeout_s: float) -> float:
    """perf_counter time of the last poll in which the logger's loop was still busy."""
    last = main_thread_cpu_ns(proc.pid)
    last_busy = time.perf_counter()
    idle, deadline = 0, time.monotonic() + timeout_s
    while idle < IDLE_POLLS:
        if time.monotonic() > deadline:
            raise BenchError(f"the logger was still busy after {timeout_s} s")
        time.sleep(POLL_S)
        now = main_thread_cpu_ns(proc.pid)
        if now is None or last is None:
            raise BenchError("the logger exited while recording (or /proc has no schedstat)")
        if now - last > BUSY_NS:
            last_busy, idle = time.perf_counter(), 0
        else:
            idle += 1
        last = now
    return last_busy


def bench_logger_service(states: list[PlantState], workdir: Path) -> float:
    """PlantStates per second the logger service received and recorded."""
    run = f"bench-logger-{os.getpid()}"
    hub, own = free_tcp_port(), free_tcp_port()
    log = workdir / "logs" / "logger.log"
    with open_session(zenoh_config("peer", [loopback(hub)])) as session, \
            Subscription(session, topics.lifecycle_all(run), Lifecycle) as life, \
            Publisher(session, topics.meta(run)) as meta, \
            Publisher(session, topics.plant_state(run, PLANT)) as pub:
        proc = spawn("dqpid.services.logger",
                     ["--run", run, "--id", "logger0", "--listen", loopback(own), "--connect",
                      loopback(hub), "--out", str(workdir / "logger-out"), "--drain-s", "0.1",
                      "--log-level", "WARNING"], log)
        try:
            wait_lifecycle(life, "logger", "ready", proc, log)
            if not (pub.wait_matched(10.0) and meta.wait_matched(10.0)):
                raise BenchError(f"the logger never subscribed:\n{log_tail(log)}")
            meta.put(_metadata(run))
            t0 = time.perf_counter()
            for s in states:
                pub.put(s)
            t1 = _wait_idle(proc, timeout_s=300.0)
            proc.terminate()
            done = wait_lifecycle(life, "logger", "stopped", proc, log, timeout_s=60.0)
        finally:
            stop(proc)
    counters = json.loads(done.detail).get("counters", {})
    channel = topics.relative(topics.plant_state(run, PLANT), run)
    written = int(counters.get(f"written:{channel}", 0))
    if written != len(states):
        raise BenchError(f"the logger wrote {written} of {len(states)} PlantStates")
    return rate(written, t1 - t0)


def bench_recorder(states: list[PlantState], path: Path) -> float:
    """PlantStates per second through McapRecorder in this process."""
    run = "bench-recorder"
    topic = topics.plant_state(run, PLANT)
    t0 = time.perf_counter()
    with McapRecorder(path, _metadata(run)) as rec:
        for s in states:
            rec.write(topic, s, checked=True)  # as the logger does: decoded at the edge
    return rate(len(states), time.perf_counter() - t0)


def bench_raw_mcap(states: list[PlantState], path: Path) -> float:
    """PlantStates per second written with the mcap library directly (same records)."""
    run = "bench-raw"
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        w.start(profile="", library="bench")
        state_schema = w.register_schema("dqpid.PlantState", "jsonschema",
                                         json.dumps(json_schema_for(PlantState)).encode())
        pose_schema = w.register_schema(POSE_IN_FRAME, "jsonschema",
                                        json.dumps(POSE_IN_FRAME_SCHEMA).encode())
        state_ch = w.register_channel(topics.plant_state(run, PLANT), "json", state_schema)
        pose_ch = w.register_channel(topics.plant_pose(run, PLANT), "json", pose_schema)
        for s in states:
            now = time.time_ns()
            w.add_message(state_ch, log_time=now, data=to_json_bytes(s), publish_time=s.t_ns)
            w.add_message(pose_ch, log_time=now, data=to_json_bytes(pose_from_state(s, now)),
                          publish_time=s.t_ns)
        w.finish()
    return rate(len(states), time.perf_counter() - t0)


def bench_logger(count: int, workdir: Path) -> dict[str, float]:
    states = plant_states(count)
    workdir.mkdir(parents=True, exist_ok=True)
    raw = bench_raw_mcap(states, workdir / "raw.mcap")
    writers = bench_writers(states, workdir)
    recorder = bench_recorder(states, workdir / "recorder.mcap")
    service = bench_logger_service(states, workdir)
    return {"msgs_per_s": service, "raw_mcap_msgs_per_s": raw, "recorder_msgs_per_s": recorder,
            "ratio": service / raw, "recorder_ratio": recorder / raw, **writers,
            "messages": float(count)}
