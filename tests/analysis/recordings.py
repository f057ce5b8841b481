"""Real recordings for the analysis tests: short in-process runs written as `dqpid run` would."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import msgspec
from mcap.reader import make_reader

from dqpid import topics
from dqpid.cli_common import scenario_with_args
from dqpid.inprocess import InprocessResult, run_inprocess
from dqpid.inprocess_recording import RUN_ID, InprocessRecorder, sim_metadata
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.recording import McapRecorder
from dqpid.schemas.messages import Heartbeat, Lifecycle
from dqpid.schemas.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]


def scenario(name: str = "husky", steps: int = 30, preset: str | None = None) -> Scenario:
    return scenario_with_args(str(ROOT / "scenarios" / f"{name}.toml"), None, steps, preset)


class _FlushingRecorder(InprocessRecorder):
    """Flushes after every step, so that `part_bytes` splits the file at step boundaries."""

    def stepped(self, step: int, res: LoopStep) -> None:
        super().stepped(step, res)
        self.recorder.flush()


def refining_scenario(steps: int = 40) -> Scenario:
    """Husky with the original preset and an invariance count of 3: it refines within 40 steps."""
    sc = scenario("husky", steps, "original")
    return msgspec.structs.replace(sc, agent=msgspec.structs.replace(sc.agent, n_invariance=3))


def record(path: Path, sc: Scenario, *, chunk_size: int = 8192, part_bytes: int | None = None,
           flush_every_step: bool = False,
           lifecycles: tuple[Lifecycle, ...] = (),
           heartbeats: tuple[Heartbeat, ...] = ()) -> InprocessResult:
    """Run `sc` in process into `path`; small chunks so that a cut file keeps most steps."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with McapRecorder(path, sim_metadata(sc), chunk_size=chunk_size,
                      part_bytes=part_bytes) as rec:
        observer = (_FlushingRecorder if flush_every_step else InprocessRecorder)(
            rec, sc.timing.control_dt_s)
        result = run_inprocess(sc, observer=observer)
        for msg in lifecycles:
            rec.write(topics.lifecycle(RUN_ID, msg.service, msg.id), msg)
        for beat in heartbeats:
            rec.write(topics.heartbeat(RUN_ID, beat.service, beat.id), beat)
    return result


def raw_messages(path: Path) -> list[tuple[str, str, dict[str, Any]]]:
    """(topic, schema name, JSON object) of every message, read with the plain mcap reader."""
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.append((channel.topic, schema.name if schema else "", json.loads(message.data)))
    return out
