"""The whole bench: sizes per mode, the order of the sections, the result's keys.

The result is a JSON object (other tools read these keys, see `KEYS`):
`{husky,husky_schedule}_lockstep.{distributed_wall_s,inprocess_wall_s,ratio,sim_speed_x,
startup_s}`, `quadrotor_lockstep.sim_speed_x`, `rtt.{zenoh,zenoh_raw,tcp}_{p50,p99}_us`,
`replay.{inserts_per_s,sample_p50_ms,sample_p99_ms,floor_sample_p99_ms,after_insert_p99_ms,
inprocess_inserts_per_s}`,
`logger.{msgs_per_s,raw_mcap_msgs_per_s}`, `agent.step_ms.{100,1000,10000,100000}`,
`rss_mb.<service kind>`; plus `machine`, `load`, `wake`, `targets`, `mode`, `command`, extra
figures.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

from dqpid import __version__
from dqpid.bench.agent_step import bench_agent
from dqpid.bench.lockstep import bench_husky, bench_quadrotor
from dqpid.bench.logger import bench_logger
from dqpid.bench.machine import CpuMeter, machine_info
from dqpid.bench.procs import BenchError
from dqpid.bench.replay import bench_replay
from dqpid.bench.rtt import bench_rtt
from dqpid.bench.targets import check_targets
from dqpid.bench.wake import bench_wake
from dqpid.recording import git_revision

AGENT_SIZES = (100, 1_000, 10_000, 100_000)
SERVICES = ("logger", "replay", "plant", "agent")
KEYS: tuple[str, ...] = (
    *(f"{run}.{k}" for run in ("husky_lockstep", "husky_schedule_lockstep")
      for k in ("distributed_wall_s", "inprocess_wall_s", "ratio", "sim_speed_x", "startup_s")),
    "quadrotor_lockstep.sim_speed_x",
    *(f"rtt.{k}" for k in ("zenoh_p50_us", "zenoh_p99_us", "zenoh_raw_p50_us",
                           "zenoh_raw_p99_us", "tcp_p50_us", "tcp_p99_us")),
    *(f"replay.{k}" for k in ("inserts_per_s", "sample_p50_ms", "sample_p99_ms",
                              "floor_sample_p99_ms", "after_insert_p99_ms",
                              "inprocess_inserts_per_s")),
    "logger.msgs_per_s", "logger.raw_mcap_msgs_per_s",
    *(f"agent.step_ms.{n}" for n in AGENT_SIZES),
    *(f"rss_mb.{s}" for s in SERVICES),
)
T = TypeVar("T")


@dataclass(frozen=True)
class BenchConfig:
    """Sample sizes of one mode (None steps: the scenario's own, 400 for Husky)."""

    mode: str
    lockstep_steps: int | None
    repeats: int  # lockstep runs per side (the fastest is reported)
    round_trips: int
    warmup: int
    replay_inserts: int
    replay_samples: int
    logger_messages: int
    agent_steps: int
    wake_calls: int


FULL = BenchConfig("full", None, 3, 5_000, 200, 50_000, 2_000, 50_000, 300, 2_000)
QUICK = BenchConfig("quick", 40, 1, 300, 30, 3_000, 100, 3_000, 20, 100)


def lookup(result: dict[str, Any], dotted: str) -> Any:
    node: Any = result
    for part in dotted.split("."):
        node = node[part]
    return node


def check_keys(result: dict[str, Any]) -> None:
    """BenchError naming every key of `KEYS` that is missing or not a finite number."""
    bad = []
    for key in KEYS:
        try:
            value = lookup(result, key)
        except (KeyError, TypeError):
            bad.append(f"{key} (missing)")
            continue
        if not isinstance(value, int | float) or not math.isfinite(value):
            bad.append(f"{key} = {value!r}")
    if bad:
        raise BenchError("bench result incomplete: " + ", ".join(bad))


def _timed(name: str, log: Callable[[str], None], fn: Callable[[], T]) -> T:
    t0 = time.perf_counter()
    log(f"  {name} ...")
    value = fn()
    log(f"  {name}: {time.perf_counter() - t0:.1f} s")
    return value


def run_bench(cfg: BenchConfig, husky: Path, husky_schedule: Path, quadrotor: Path,
              workdir: Path | None = None,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Every measurement of `cfg`, the machine, its load and the targets (see module doc)."""
    meter = CpuMeter()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    with tempfile.TemporaryDirectory(prefix="dqpid-bench-") as tmp:
        work = workdir if workdir is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        husky_r, rss = _timed("husky lockstep, distributed vs in-process", log, lambda: (
            bench_husky(husky, cfg.lockstep_steps, cfg.repeats, work / "lockstep")))
        schedule_r, rss_s = _timed("husky-schedule lockstep, distributed vs in-process", log,
                                   lambda: bench_husky(husky_schedule, cfg.lockstep_steps,
                                                       cfg.repeats, work / "schedule"))
        rss = {k: max(v, rss_s.get(k, 0.0)) for k, v in rss.items()}
        result: dict[str, Any] = {"husky_lockstep": husky_r,
                                  "husky_schedule_lockstep": schedule_r, "rss_mb": rss}
        result["quadrotor_lockstep"] = _timed("quadrotor lockstep, in-process", log, lambda: (
            bench_quadrotor(quadrotor, cfg.lockstep_steps, cfg.repeats)))
        result["rtt"] = _timed("round trip, zenoh vs tcp", log, lambda: (
            bench_rtt(cfg.round_trips, cfg.warmup, work / "rtt")))
        result["replay"] = _timed("replay, service vs in-process", log, lambda: (
            bench_replay(cfg.replay_inserts, cfg.replay_samples, work / "replay")))
        result["logger"] = _timed("logger, service vs raw mcap", log, lambda: (
            bench_logger(cfg.logger_messages, work / "logger")))
        result["agent"] = _timed("agent step vs centroids", log, lambda: (
            bench_agent(AGENT_SIZES, cfg.agent_steps)))
        result["wake"] = _timed("the same work hot and after a sleep", log, lambda: (
            bench_wake(cfg.wake_calls)))
    result.update(mode=cfg.mode, started=started, version=__version__, revision=git_revision(),
                  machine=machine_info(),
                  load=meter.report())
    result["targets"] = check_targets(result)
    check_keys(result)
    return result
