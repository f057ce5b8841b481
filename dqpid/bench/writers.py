"""MCAP writers side by side: DQPID's own (`dqpid/mcap_writer.py`) and foxglove-sdk's.

Each writes the same two records per PlantState as `logger.bench_raw_mcap` (msgspec JSON of
the state and of its foxglove pose, JSON Schemas, 1 MiB zstd chunks) and, as the logger's
recorder does, makes the file durable at least once a second (flush the open chunk, fsync).
That is the writer with the message encoding, without the recorder's checks and counts, so the
two figures compare the writers alone: which one the recorder uses, and why, is in
docs/benchmarks.md.

foxglove-sdk: `open_mcap` with two JSON channels of their own `foxglove.Context`, one
compression thread (the logger shares the cores with the run; the SDK's default is one per
physical CPU); its `flush()` ends the open chunk and flushes the file, an fsync follows. It
has no publish time of its own: it writes the log time there.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import foxglove

from dqpid import topics
from dqpid.bench.samples import PLANT
from dqpid.bench.stats import rate
from dqpid.mcap_writer import McapWriter
from dqpid.schemas.foxglove import POSE_IN_FRAME, POSE_IN_FRAME_SCHEMA, pose_from_state
from dqpid.schemas.messages import PlantState, json_schema_for, to_json_bytes

CHUNK_SIZE = 1024 * 1024
FLUSH_S = 1.0
RUN = "bench-writers"


def _schema(name: str) -> bytes:
    schema = POSE_IN_FRAME_SCHEMA if name == POSE_IN_FRAME else json_schema_for(PlantState)
    return json.dumps(schema).encode()


def write_with_sdk(states: list[PlantState], path: Path) -> None:
    ctx = foxglove.Context()
    options = foxglove.mcap.MCAPWriteOptions(chunk_size=CHUNK_SIZE, compression_threads=0,
                                             compression=foxglove.mcap.MCAPCompression.Zstd)
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=ctx, writer_options=options)
    fd = os.open(path, os.O_RDONLY)  # fsync through any descriptor syncs the file
    try:
        state_ch, pose_ch = (
            foxglove.Channel(topic, message_encoding="json", context=ctx,
                             schema=foxglove.Schema(name=name, encoding="jsonschema",
                                                    data=_schema(name)))
            for topic, name in ((topics.plant_state(RUN, PLANT), "dqpid.PlantState"),
                                (topics.plant_pose(RUN, PLANT), POSE_IN_FRAME)))
        last = time.monotonic()
        for s in states:
            now = time.time_ns()
            state_ch.log(to_json_bytes(s), log_time=now)
            pose_ch.log(to_json_bytes(pose_from_state(s, now)), log_time=now)
            if time.monotonic() - last >= FLUSH_S:
                writer.flush()
                os.fsync(fd)
                last = time.monotonic()
        writer.close()
    finally:
        os.close(fd)


def write_with_own(states: list[PlantState], path: Path) -> None:
    with open(path, "wb") as f:
        w = McapWriter(f, chunk_size=CHUNK_SIZE)
        w.start(profile="", library="bench")
        state_ch, pose_ch = (
            w.register_channel(topic, "json", w.register_schema(name, "jsonschema",
                                                                _schema(name)))
            for topic, name in ((topics.plant_state(RUN, PLANT), "dqpid.PlantState"),
                                (topics.plant_pose(RUN, PLANT), POSE_IN_FRAME)))
        last = time.monotonic()
        for s in states:
            now = time.time_ns()
            w.add_message(state_ch, log_time=now, data=to_json_bytes(s), publish_time=s.t_ns)
            w.add_message(pose_ch, log_time=now, data=to_json_bytes(pose_from_state(s, now)),
                          publish_time=s.t_ns)
            if time.monotonic() - last >= FLUSH_S:
                w.flush()
                os.fsync(f.fileno())
                last = time.monotonic()
        w.finish()


def bench_writers(states: list[PlantState], workdir: Path) -> dict[str, float]:
    """PlantStates per second of wall time and of this process's CPU time, per writer."""
    out: dict[str, float] = {}
    for name, write in (("own", write_with_own), ("sdk", write_with_sdk)):
        c0, t0 = time.process_time(), time.perf_counter()
        write(states, workdir / f"writer-{name}.mcap")
        out[f"{name}_writer_msgs_per_s"] = rate(len(states), time.perf_counter() - t0)
        out[f"{name}_writer_cpu_msgs_per_s"] = rate(len(states), time.process_time() - c0)
    return out
