"""Rebuild a run's trace and summary from its MCAP recording alone.

The per-tick columns come from `PlantState` (one per control tick), the per-step columns from
`AgentStatus`: the status an agent publishes for step k is taken after it learned from step
k − 1 and chose the gains of step k, so step k's reward, ε and table counts are those of
status k + 1, and the depth beside step k's ticks is status k's. A run that began with the
relay autotune says so in its StepResult(0) (`autotune_gains`, and `t_ns` the prefix's end):
the ticks before it are the prefix (counted in the metrics, no step row), and learning step k
is the k-th block of ticks after them. With these alignments the summary equals the in-process
one for the same scenario and seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dqpid.analysis.coverage import TickCoverage, first_per_tick, ranges_text, tick_coverage
from dqpid.analysis.recording import RunRecording, read_run
from dqpid.analysis.trace import RunTrace, no_harm_info, summarize, summarize_run
from dqpid.errors import RecordingError
from dqpid.schemas.messages import AgentStatus, GainCommand, PlantState, StepResult
from dqpid.schemas.scenario import Scenario, scenario_from_dict

PLANT_PREFIX, AGENT_PREFIX = "plant", "agent"  # agent i commands plant i (the run's plan)


DEFAULT_PLANT = f"{PLANT_PREFIX}0"  # the pair a summary or report shows unless told otherwise


def is_pair_plant(plant_id: str) -> bool:
    """Whether `plant_id` is a plant id a run's plan gives ("plant<i>")."""
    return plant_id.startswith(PLANT_PREFIX) and plant_id.removeprefix(PLANT_PREFIX).isdigit()


def pair_index(plant_id: str) -> int:
    """i of "plant<i>"; RecordingError for an id a run's plan never gives a plant."""
    if not is_pair_plant(plant_id):
        raise RecordingError(f"{plant_id!r} is not a plant id of a run (plant0, plant1, ...)")
    return int(plant_id.removeprefix(PLANT_PREFIX))


def agent_of(plant_id: str) -> str:
    """The agent that commands `plant_id` in a run ("plant1" -> "agent1")."""
    return f"{AGENT_PREFIX}{pair_index(plant_id)}"


def scenario_of(rec: RunRecording) -> Scenario:
    """The scenario recorded in the run metadata."""
    import tomllib

    try:
        raw = tomllib.loads(rec.metadata.scenario_toml)
    except tomllib.TOMLDecodeError as exc:
        raise RecordingError(
            f"{rec.parts[0]}: recorded scenario is not valid TOML: {exc}"
        ) from None
    return scenario_from_dict(raw, f"{rec.parts[0]} (recorded scenario)")


def trace_from_recording(
    rec: RunRecording, plant_id: str = "plant0", agent_id: str = "agent0"
) -> RunTrace:
    """Columns of one plant/agent pair, in tick and step order."""
    # One state per tick: a tick recorded twice must not make its step look incomplete.
    states = first_per_tick(m for m in rec.of_type(PlantState) if m.plant_id == plant_id)
    if not states:
        raise RecordingError(f"{rec.parts[0]}: no PlantState of {plant_id!r} recorded")
    status = {m.step: m for m in _statuses(rec) if m.agent_id == agent_id}
    scenario = scenario_of(rec)
    ticks_per_step = scenario.timing.ticks_per_step
    prefix = autotune_of(rec, plant_id, scenario)
    first = 0 if prefix is None else int(prefix["ticks"])
    # Group by tick number, not position: a recording with a gap (a logger restarted after a
    # kill) must not shift later steps against their status; incomplete steps are left out.
    by_step: dict[int, list[PlantState]] = {}
    for s in states:  # prefix ticks fall in negative steps
        by_step.setdefault((s.tick - first) // ticks_per_step, []).append(s)
    trace = RunTrace()
    for k in sorted(by_step):
        chunk = by_step[k]
        if len(chunk) != ticks_per_step:
            continue
        now, after = (status.get(k), status.get(k + 1)) if k >= 0 else (None, None)
        depth = float(max(now.depth)) if now is not None and now.depth else 0.0
        trace.add_ticks(
            t_s=np.array([s.t_ns for s in chunk]) / 1e9,
            ref=np.array([s.ref for s in chunk]),
            y_raw=np.array([s.y_raw for s in chunk]),
            y_filt=np.array([s.y_filt for s in chunk]),
            u=np.array([s.u for s in chunk]),
            pose=np.array([(s.x_m, s.y_m, s.z_m, s.yaw_rad, _angle(s.roll_rad),
                            _angle(s.pitch_rad)) for s in chunk]),
            gains=np.array([s.gains for s in chunk]),
            depth=np.full(len(chunk), depth),
        )
        # No reward: no transition was learned at that step (e.g. a decision dropped after a
        # realtime network gap); like a step without a status, it has no step row.
        if after is not None and after.reward:
            trace.add_step(
                step_t_s=chunk[-1].t_ns / 1e9,
                reward=list(after.reward),
                epsilon=float(np.mean(after.epsilon)) if after.epsilon else 0.0,
                max_depth=max(after.max_depth, default=0),
                tables=sum(after.tables),
                centroids=sum(after.centroids),
            )
    return trace


def autotune_of(rec: RunRecording, plant_id: str, scenario: Scenario) -> dict[str, Any] | None:
    """`{t1_s, ticks, gains}` of the autotune prefix `plant_id` ran (None: it ran none)."""
    zero = next((m for m in rec.of_type(StepResult) if m.plant_id == plant_id and m.step == 0
                 and m.autotune_gains), None)
    if zero is None:
        return None
    dt_s = scenario.timing.control_dt_s
    ticks = round(zero.t_ns / 1e9 / dt_s)
    return {"t1_s": ticks * dt_s, "ticks": ticks, "gains": list(zero.autotune_gains)}


def coverage_of(rec: RunRecording, plant_id: str, scenario: Scenario,
                steps_done: int = 0) -> TickCoverage:
    """Which ticks of `plant_id` the recording holds and misses (coverage.py)."""
    agent_id = agent_of(plant_id) if is_pair_plant(plant_id) else ""
    states = [r.message for r in rec.records
              if isinstance(r.message, PlantState) and r.message.plant_id == plant_id]
    results = [r.message for r in rec.records
               if isinstance(r.message, StepResult) and r.message.plant_id == plant_id]
    statuses = [s for s in _statuses(rec) if s.agent_id == agent_id]
    prefix = autotune_of(rec, plant_id, scenario)
    return tick_coverage(states, results, statuses,
                         prefix_ticks=int(prefix["ticks"]) if prefix else 0,
                         ticks_per_step=scenario.timing.ticks_per_step, steps_done=steps_done)


def holes_note(cov: TickCoverage, metric_ticks: int) -> str | None:
    """What metrics over a recording with holes must say (None: no hole)."""
    if not cov.missing:
        return None
    return (f"computed over the {metric_ticks} ticks of complete learning steps recorded, of "
            f"{cov.expected} the plant ran: the recording misses {cov.expected - cov.recorded} "
            f"({ranges_text(cov.missing)})")


def _angle(value: float | None) -> float:
    """An attitude angle, NaN where the recording has none (made before they were sent)."""
    return float("nan") if value is None else value


def _statuses(rec: RunRecording) -> list[AgentStatus]:
    try:
        return rec.of_type(AgentStatus)
    except RecordingError:
        return []  # a fixed-gain run has no agent


def summary_from_recording(
    source: Path | RunRecording, wall_time_s: float | None = None,
    plant_id: str = DEFAULT_PLANT, steps_done: int = 0,
) -> dict[str, Any]:
    """The summary dictionary of a recorded run's plant/agent pair (same keys and code as
    `dqpid sim`); plant0 and its agent unless told otherwise.

    `source` is a recording's path, or a recording already read (so callers that need the
    messages too read the file once). `recording` says what the file holds and misses (its
    `ticks_*` keys are the pair's, coverage.py; `steps_done`: how far the run got by the
    supervisor's account); a recording with holes adds `metrics_note` saying so.
    """
    rec = source if isinstance(source, RunRecording) else read_run(source)
    scenario = scenario_of(rec)
    agent_id = agent_of(plant_id)
    trace = trace_from_recording(rec, plant_id, agent_id)
    arrays = trace.arrays()
    last = max(
        (s for s in _statuses(rec) if s.agent_id == agent_id), key=lambda s: s.step, default=None
    )
    info: dict[str, Any] = {}
    if last is not None:
        info = {
            "max_depth": max(last.max_depth, default=0),
            "tables": sum(last.tables),
            "centroids": sum(last.centroids),
        }
        if last.no_harm is not None:
            nh = last.no_harm
            info["no_harm"] = no_harm_info(nh.reverts, nh.promotions, nh.restores, nh.changes,
                                           nh.incumbent)
    summary = summarize_run(
        scenario,
        arrays,
        baseline=None,
        wall_time_s=wall_time_s if wall_time_s is not None else float("nan"),
        version=rec.metadata.versions.get("dqpid", ""),
        agent=info,
        autotune=autotune_of(rec, plant_id, scenario),
    )
    cov = coverage_of(rec, plant_id, scenario, steps_done)
    note = holes_note(cov, len(arrays["t_s"]))
    if note is not None:
        summary["metrics_note"] = note
    summary["recording"] = {
        **cov.as_dict(),
        "messages_per_topic": dict(rec.counts),
        "dropped": rec.dropped,
        "undecodable": rec.undecodable,
        "complete": rec.complete,
        "lost_bytes": rec.lost_bytes,
        "recovered": [dict(r) for r in rec.recovered],
        "parts": [str(p) for p in rec.parts],
    }
    return summary


def pair_summary(rec: RunRecording, scenario: Scenario, index: int,
                 steps_done: int = 0) -> dict[str, Any]:
    """One plant/agent pair of a run: what was recorded of it (`recording`: its ticks
    expected, recorded and missing) and its whole-run metrics."""
    pid, aid = f"{PLANT_PREFIX}{index}", f"{AGENT_PREFIX}{index}"
    cov = coverage_of(rec, pid, scenario, steps_done)
    results = sum(1 for r in rec.records if isinstance(r.message, StepResult)
                  and r.message.plant_id == pid)
    commands = {r.message.step for r in rec.records if isinstance(r.message, GainCommand)
                and r.message.agent_id == aid}
    statuses = [r.message for r in rec.records if isinstance(r.message, AgentStatus)
                and r.message.agent_id == aid]
    entry: dict[str, Any] = {
        "agent": aid,
        "recording": cov.as_dict(),
        "step_results_recorded": results,
        "command_steps_recorded": len(commands),
    }
    if statuses:
        last = max(statuses, key=lambda s: s.step)
        entry.update(last_status_step=last.step, skipped_foreign=last.skipped_foreign,
                     max_depth=max(last.max_depth, default=0), tables=sum(last.tables),
                     final_gains=list(last.gains))
    try:
        trace = trace_from_recording(rec, pid, aid)
    except RecordingError as exc:
        entry["error"] = str(exc)
        return entry
    arrays = trace.arrays()
    s = summarize(arrays, dt_s=scenario.timing.control_dt_s,
                  band_rel=scenario.agent.band_rel, band_abs=scenario.agent.band_abs, header={},
                  dofs=scenario.dofs)
    entry["metrics"] = {k: s["metrics"][k] for k in ("iae", "rmse", "iae_final", "rmse_final")}
    note = holes_note(cov, len(arrays["t_s"]))
    if note is not None:
        entry["metrics_note"] = note
    entry["metrics_raw"] = {k: s["metrics_raw"][k] for k in ("iae", "rmse")}
    return entry
