"""`dqpid report`: figures, metrics.json and report.html of a run, from its MCAP file alone.

Everything comes from the recording (`read_run`), never from the bus or a process's memory, so a
file copied from another machine, a truncated file from a killed run (what its complete chunks
hold; the lost bytes are stated), a multi-part recording and an older schema version all report.

Invariants:
- The metrics are `summary_from_recording`'s, the code behind `dqpid run`'s summary.json, so the
  report and summary.json agree number for number (wall time aside: here it is the span of the
  plant's wall clocks). The report adds what only the file knows: messages per channel, the
  recorder's drops, rejects from the services' final Lifecycle details, each service's
  heartbeats and its longest silence between two of them (a loop that stalled shows here),
  refinement events.
- Per-step learner columns follow from_recording's alignment: step k's reward, ε and table
  counts are AgentStatus k + 1's; the depth beside step k's ticks is AgentStatus k's.
- The tables are of one plant/agent pair (plant0 and agent0 unless told which plant); a
  fleet's report draws and measures every pair as well (fleet_report.py), unless one is named
  (`--plant`), when it draws that one and lists every pair's summary (`plants`).
- A file that is not a DQPID recording, or holds no complete learning step of the pair, raises
  RecordingError; the report writes only inside its output folder.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqpid.analysis.coverage import coverage_text
from dqpid.analysis.from_recording import (
    DEFAULT_PLANT,
    agent_of,
    autotune_of,
    is_pair_plant,
    pair_index,
    pair_summary,
    scenario_of,
    summary_from_recording,
    trace_from_recording,
)
from dqpid.analysis.metrics import DOF_NAMES, depth_reached_times, learner_names
from dqpid.analysis.recording import RunRecording, read_run
from dqpid.errors import RecordingError
from dqpid.recording import RECORDING_FILE
from dqpid.schemas.messages import (
    REJOINED_AT,
    RESUMED_AT,
    SCHEMA_VERSION,
    AgentStatus,
    Heartbeat,
    Lifecycle,
    PlantState,
)
from dqpid.schemas.scenario import Scenario

Array = NDArray[np.float64]
MAHALANOBIS_NOTE = (
    "The original's figure: the mean of sqrt(e' C^-1 e) with C the covariance of these same "
    "errors. Because C is estimated from the errors themselves, mean(d^2) = D(n-1)/n < D, so the "
    "mean is always <= sqrt(D) for D DOF (sqrt(2) for two) whatever the tracking quality: it "
    "describes the errors' shape, not their size. Reported only for comparison with the paper."
)


@dataclass(frozen=True)
class StepSeries:
    """Learner columns per learning step k (rows) and sub-learner (columns); NaN: no status."""

    t_s: Array  # (n,) simulated time at the end of step k
    reward: Array  # (n, L) reward of step k
    epsilon: Array  # (n, L) ε recorded after step k
    tables: Array  # (n, L) tables after step k
    centroids: Array  # (n, L)
    depth: Array  # (n, L) depth of the tables step k's action came from


@dataclass(frozen=True)
class ReportData:
    """What the figures and the page are drawn from."""

    scenario: Scenario
    plant_id: str
    agent_id: str
    plants: list[str]  # every plant id with PlantStates in the recording, in pair order
    arrays: dict[str, Array]  # the trace's columns (complete steps of the plant)
    steps: StepSeries
    dof_depth: Array  # (ticks, n_dof) depth of the tree each DOF's gains came from
    refinements: list[dict[str, Any]]
    title: str
    autotune_s: float = 0.0  # the run began with this many simulated s of relay autotune


@dataclass(frozen=True)
class Report:
    out: Path
    html: Path
    metrics_json: Path
    figures: tuple[Path, ...]
    metrics: dict[str, Any]
    warnings: tuple[str, ...]


def resolve_source(source: str | Path) -> tuple[Path, Path]:
    """(first MCAP file, run folder) of RUN.mcap or RUN_DIR; RecordingError if there is none."""
    p = Path(source)
    if p.is_dir():
        if not (p / RECORDING_FILE).is_file():
            hint = ("; `dqpid sim` writes one only with --record"
                    if (p / "trace.npz").is_file() else "; give the recording's path")
            raise RecordingError(f"{p}: a folder without {RECORDING_FILE}{hint}")
        return p / RECORDING_FILE, p
    if not p.exists():
        raise RecordingError(f"{p}: recording not found")
    return p, p.parent


def _statuses(rec: RunRecording, agent_id: str) -> list[AgentStatus]:
    return [r.message for r in rec.records
            if isinstance(r.message, AgentStatus) and r.message.agent_id == agent_id]


def step_series(statuses: list[AgentStatus], n_steps: int, step_s: float,
                prefix_steps: int = 0) -> StepSeries:
    """Per-step learner columns in from_recording's alignment (see the module docstring), one
    row per block of a step's ticks; the first `prefix_steps` blocks (an autotune prefix) are
    no learning step and stay NaN."""
    by_step = {s.step: s for s in statuses}
    n_learners = max((len(s.tables) for s in statuses), default=1) or 1

    def column(name: str, offset: int) -> Array:
        out = np.full((n_steps, n_learners), np.nan)
        for k in range(n_steps):
            status = by_step.get(k - prefix_steps + offset) if k >= prefix_steps else None
            values = getattr(status, name) if status is not None else ()
            if len(values) == n_learners:  # () when the agent had no finite reward to send
                out[k] = values
        return out

    return StepSeries(
        t_s=(np.arange(n_steps, dtype=np.float64) + 1) * step_s, reward=column("reward", 1),
        epsilon=column("epsilon", 1), tables=column("tables", 1),
        centroids=column("centroids", 1), depth=column("depth", 0),
    )


def dof_depth(depth: Array, ticks_per_step: int, n_dof: int = 2) -> Array:
    """Per tick and DOF, the depth of the tree its gains came from (joint: one tree for all)."""
    # NaN (no status for the step) stays NaN: the figure shows a gap, not a made-up depth.
    per_step = depth if depth.shape[1] == n_dof else np.repeat(
        np.max(depth, axis=1, keepdims=True), n_dof, axis=1)
    return np.repeat(per_step, ticks_per_step, axis=0)


def refinement_events(statuses: list[AgentStatus], step_s: float,
                      dofs: tuple[str, ...] = DOF_NAMES) -> list[dict[str, Any]]:
    """Tables the learner created, with the step whose learning update created them.

    kind: "zoom" (deeper than its parent) or "move" (same depth, recentred); "?" when the
    parent's depth is unknown (its creation was not recorded, e.g. a truncated file).
    """
    depth_of: dict[tuple[int, int], int] = {}  # (learner, table) -> depth; roots are table 0
    events = []
    for s in sorted(statuses, key=lambda m: m.step):
        for r in s.refinements:
            parent = depth_of.get((r.learner, r.parent), 1 if r.parent == 0 else None)
            depth_of[r.learner, r.child] = r.depth
            kind = "?" if parent is None else ("zoom" if r.depth > parent else "move")
            names = learner_names(len(s.tables), dofs)  # one per DOF, or one joint learner
            tunes = names[r.learner] if r.learner < len(names) else str(r.learner)
            events.append({
                "step": s.step - 1, "t_s": s.t_ns / 1e9 if s.t_ns else s.step * step_s,
                "learner": r.learner, "tunes": tunes, "parent": r.parent, "child": r.child,
                "depth": r.depth,
                "kind": kind, "centre": list(r.centre),
            })
    return events


# Lifecycle states that begin or end a process: a silence runs from a beat to the next of
# these or to the next beat (a restarted process's start-up before its first beat is none).
_PROCESS_EDGES = frozenset({"starting", "stopping", "stopped", "failed"})


def heartbeat_figures(rec: RunRecording) -> dict[str, dict[str, Any]]:
    """Per service, the heartbeats recorded and its longest silence: the longest time from one
    of its beats to its next beat or the next start or end of one of its processes (by the
    senders' wall clocks). A loop killed as hung ends such a silence with its restart's
    "starting"; a silence the recording never sees end (a process killed at the end of the
    run, the logger's own last beats) is not counted. Heartbeats are best effort: one
    dropped beat reads as about two seconds."""
    events: dict[str, list[tuple[int, bool]]] = {}  # key -> (wall ns, is a beat)
    for r in rec.records:
        msg = r.message
        if isinstance(msg, Heartbeat):
            events.setdefault(f"{msg.service}/{msg.id}", []).append((msg.wall_t_ns, True))
        elif isinstance(msg, Lifecycle) and msg.state in _PROCESS_EDGES:
            events.setdefault(f"{msg.service}/{msg.id}", []).append((msg.wall_t_ns, False))
    out: dict[str, dict[str, Any]] = {}
    for key, evs in events.items():
        evs.sort()
        beats = sum(beat for _, beat in evs)
        if not beats:
            continue
        silences = [b - a for (a, beat), (b, _) in pairwise(evs) if beat]
        out[key] = {"heartbeats": beats,
                    "longest_silence_s": max(silences) / 1e9 if silences else None}
    return out


def _new_service() -> dict[str, Any]:
    return {"stops": 0, "starts": 0, "rejected": {}, "events": []}


def service_reports(rec: RunRecording) -> dict[str, dict[str, Any]]:
    """Per service, its final Lifecycle (stopped/failed), rejects summed over its restarts,
    how often a process of it started (`starts`; a process killed with -9 never reports its
    stop, but its successor's start is recorded), what its starts came to (`events`: e.g.
    "resumed at step 100", "back at step 124 from its step-100 checkpoint: 24 steps of
    learning lost") and its heartbeat figures."""
    out: dict[str, dict[str, Any]] = {}
    for r in rec.records:
        msg = r.message
        if not isinstance(msg, Lifecycle):
            continue
        key = f"{msg.service}/{msg.id}"
        if msg.state == "starting":
            out.setdefault(key, _new_service())["starts"] += 1
            continue
        if msg.state == "ready" and msg.detail.startswith(RESUMED_AT):
            out.setdefault(key, _new_service())["events"].append(msg.detail)
            continue
        if msg.state == "running" and msg.detail.startswith(REJOINED_AT):
            out.setdefault(key, _new_service())["events"].append(msg.detail)
            continue
        if msg.state not in ("stopped", "failed"):
            continue
        entry = out.setdefault(key, _new_service())
        entry.update(state=msg.state, stops=entry["stops"] + 1)
        detail = _json_object(msg.detail)
        if detail is None:
            entry.update(exit_code=None, counters={}, detail=msg.detail)
            continue
        # Each process counts from zero, so a restarted service's rejects add up.
        for reason, n in _int_items(detail.get("rejected")):
            entry["rejected"][reason] = entry["rejected"].get(reason, 0) + n
        entry.update(exit_code=detail.get("exit_code"), counters=dict(_int_items(
            detail.get("counters"))), detail="")
    for key, figures in heartbeat_figures(rec).items():
        out.setdefault(key, _new_service()).update(figures)
    return out


def _json_object(text: str) -> dict[str, Any] | None:
    try:
        value = json.loads(text)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def _int_items(value: Any) -> list[tuple[str, int]]:
    if not isinstance(value, dict):
        return []
    return [(str(k), int(v)) for k, v in value.items() if isinstance(v, (int, float))]


def _wall_time_s(rec: RunRecording, plant_id: str) -> float:
    walls = [m.wall_t_ns for m in rec.of_type(PlantState) if m.plant_id == plant_id]
    span = (max(walls) - min(walls)) / 1e9 if walls and min(walls) > 0 else 0.0
    return span if span > 0 else float("nan")


def report_metrics(rec: RunRecording, source: Path, data: ReportData) -> dict[str, Any]:
    """summary_from_recording's dictionary plus what only the recording knows."""
    summary = summary_from_recording(rec, wall_time_s=_wall_time_s(rec, data.plant_id),
                                     plant_id=data.plant_id)
    services = service_reports(rec)
    rejected: dict[str, int] = {}
    for entry in services.values():
        for reason, n in entry["rejected"].items():
            rejected[reason] = rejected.get(reason, 0) + n
    meta = rec.metadata
    summary["run"] = {
        "run_id": meta.run_id, "scenario_name": meta.scenario_name, "seed": meta.seed,
        "versions": dict(meta.versions), "git_revision": meta.git_revision,
        "schema_version": meta.schema_version, "reader_schema_version": SCHEMA_VERSION,
        "wall_t_ns": meta.wall_t_ns,
    }
    plants = data.plants
    summary["recording"].update(
        recorder_counts=rec.recorder_counts, unknown_topics=list(rec.unknown_topics),
        plants=plants, agent_statuses=len(_statuses(rec, data.agent_id)),
        steps_recorded=int(data.steps.t_s.size), steps_planned=data.scenario.steps,
    )
    summary["plant_id"], summary["agent_id"] = data.plant_id, data.agent_id
    if "agent" in summary:  # per DOF: the depths of its own tree (no status: depth 0)
        depth = np.nan_to_num(data.dof_depth, nan=0.0)
        summary["agent"]["depth_reached_s_per_dof"] = {
            name: depth_reached_times(data.arrays["t_s"], depth[:, d])
            for d, name in enumerate(data.scenario.dofs)}
    pairs = [pid for pid in plants if is_pair_plant(pid)]  # a stray id is listed, not paired
    if len(pairs) > 1:  # a fleet: every pair beside the one drawn
        summary["plants"] = {pid: pair_summary(rec, data.scenario, pair_index(pid))
                             for pid in pairs}
    summary["services"] = services
    summary["rejected"] = rejected
    summary["refinements"] = data.refinements
    summary["mahalanobis_note"] = MAHALANOBIS_NOTE
    return summary


def _plant_ticks(rec: RunRecording, plant_id: str) -> int:
    return sum(isinstance(r.message, PlantState) and r.message.plant_id == plant_id
               for r in rec.records)


def recorded_plants(rec: RunRecording) -> list[str]:
    """The plant ids with PlantStates in the recording, in pair order (plant0, plant1, ...)."""
    ids = {r.message.plant_id for r in rec.records if isinstance(r.message, PlantState)}
    return sorted(ids, key=lambda p: (len(p), p))


def load_report_data(rec: RunRecording, plant_id: str = DEFAULT_PLANT) -> ReportData:
    """The trace and learner series of one plant and its agent; RecordingError without a
    complete step of it."""
    agent_id = agent_of(plant_id)
    plants = recorded_plants(rec)
    ticks = _plant_ticks(rec, plant_id)
    if ticks == 0:
        cut = (f"; the file is cut short ({rec.lost_bytes} bytes after its last intact record)"
               if not rec.complete else "")
        if plants and plant_id not in plants:
            raise RecordingError(f"{rec.parts[0]}: no plant {plant_id!r} in this recording; "
                                 f"plants recorded: {', '.join(plants)} (choose one with "
                                 f"--plant){cut}")
        if not rec.complete:  # a cut file: what is missing is the point, not what is there
            others = (f"; the readable part holds {len(rec.records)} messages of other kinds"
                      if rec.records else "")
            raise RecordingError(
                f"{rec.parts[0]}: no PlantState of {plant_id!r} in the readable part: the file "
                f"is cut short, {rec.lost_bytes} bytes after its last intact record cannot be "
                "read (a recording is readable up to the last chunk its logger flushed, about "
                f"once a second){others}")
        unknown = (f"; channels of unknown schemas: {list(rec.unknown_topics)}"
                   if rec.unknown_topics else "")
        raise RecordingError(f"{rec.parts[0]}: no PlantState of {plant_id!r} recorded "
                             f"(decoded topics: {list(rec.topics)}{unknown})")
    scenario = scenario_of(rec)
    tps = scenario.timing.ticks_per_step
    trace = trace_from_recording(rec, plant_id, agent_id)
    arrays = trace.arrays()
    n_steps = len(arrays["t_s"]) // tps
    if n_steps == 0:
        raise RecordingError(f"{rec.parts[0]}: {ticks} PlantState ticks of {plant_id!r}, fewer "
                             f"than one learning step ({tps} ticks): nothing to report")
    step_s = tps * scenario.timing.control_dt_s
    statuses = _statuses(rec, agent_id)
    autotune = autotune_of(rec, plant_id, scenario)
    prefix_steps = int(autotune["ticks"]) // tps if autotune else 0
    steps = step_series(statuses, n_steps, step_s, prefix_steps)
    pair = f", {plant_id}/{agent_id}" if len(plants) > 1 else ""
    title = (f"{scenario.name} - seed {scenario.seed}, preset {scenario.preset}, "
             f"run {rec.metadata.run_id}{pair}")
    return ReportData(scenario=scenario, plant_id=plant_id, agent_id=agent_id, plants=plants,
                      arrays=arrays, steps=steps,
                      dof_depth=dof_depth(steps.depth, tps, scenario.n_dof),
                      refinements=refinement_events(statuses, step_s, scenario.dofs),
                      title=title,
                      autotune_s=float(autotune["t1_s"]) if autotune else 0.0)


def loss_warnings(rec: RunRecording, data: ReportData,
                  metrics: dict[str, Any] | None = None) -> list[str]:
    """What reading found missing, one sentence each (empty for a clean recording).

    `metrics`: report_metrics's dictionary, whose `recording` names the holes in the plant's
    ticks (coverage.py): a hole in the middle is said as such, not as a run cut short.
    """
    out = []
    if not rec.complete:
        out.append(f"the recording is incomplete (its writer did not finish): {rec.lost_bytes} "
                   f"bytes after the last intact record were lost; the report covers what the "
                   f"complete chunks hold")
    for r in rec.recovered:
        out.append(f"{r['path']} was recovered (its writer died before finishing it): "
                   f"{r['lost_bytes']} bytes after its last intact record were lost"
                   + (f" (the torn original is kept as {r['torn_copy']})"
                      if r.get("torn_copy") else ""))
    cov = (metrics or {}).get("recording", {})
    tps = data.scenario.timing.ticks_per_step
    prefix = round(data.autotune_s / data.scenario.timing.control_dt_s)
    if cov.get("missing_ticks"):
        steps = [((a - prefix) // tps, (b - prefix) // tps) for a, b in cov["missing_ticks"]
                 if b >= prefix]
        text = coverage_text(cov)  # "... missing (ticks a–b, ...)"
        if steps:
            text = text[:-1] + "; learning steps " + ", ".join(
                f"{a}–{b}" if a != b else f"{a}" for a, b in steps[:4]) + (
                ", …" if len(steps) > 4 else "") + ")"
        out.append(f"{text}: the metrics cover only the complete learning steps recorded")
    reached, planned = _steps_reached(cov, prefix, tps), data.scenario.steps
    if reached < planned:
        out.append(f"the run reached learning step {reached} of the scenario's {planned} (as "
                   f"far as the recording attests: it was stopped or failed there, its logger "
                   f"stopped recording, or fewer were planned with --steps)")
    if cov.get("duplicate_ticks"):
        out.append(f"{cov['duplicate_ticks']} ticks were recorded twice; each counts once "
                   f"(the first recorded)")
    if rec.undecodable:
        out.append(f"messages that did not decode with their schema: {rec.undecodable}")
    if rec.unknown_topics:
        out.append(f"channels with schemas this reader does not know: {list(rec.unknown_topics)}")
    if rec.dropped:
        out.append(f"the recorder refused messages: {rec.dropped}")
    if rec.metadata.schema_version != SCHEMA_VERSION:
        out.append(f"recorded with schema version {rec.metadata.schema_version} (this reader: "
                   f"{SCHEMA_VERSION}); fields it lacks take their defaults")
    return out


def _steps_reached(cov: dict[str, Any], prefix_ticks: int, ticks_per_step: int) -> int:
    expected = int(cov.get("ticks_expected", 0))
    return max(0, (expected - prefix_ticks) // ticks_per_step)


def finite(value: Any) -> Any:
    """A copy with NaN and infinities replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def build_report(source: str | Path, out: str | Path | None = None,
                 plant_id: str | None = None) -> Report:
    """Read the recording, write figures, metrics.json and report.html into `out` (default
    RUN_DIR/report, or RUN_DIR/report-<plant> for a plant named other than plant0): of every
    pair of a fleet (fleet_report.py), or of `plant_id` and its agent when it is given."""
    from dqpid.analysis.figures import write_figures
    from dqpid.analysis.fleet_report import draw_fleet, fleet_pairs
    from dqpid.analysis.report_html import render_html

    mcap, run_dir = resolve_source(source)
    rec = read_run(mcap)
    pairs = fleet_pairs(rec) if plant_id is None else []
    plant_id = plant_id or DEFAULT_PLANT
    data = load_report_data(rec, plant_id)
    metrics = report_metrics(rec, mcap, data)
    warnings = loss_warnings(rec, data, metrics)
    default = "report" if plant_id == DEFAULT_PLANT else f"report-{plant_id}"
    folder = Path(out) if out is not None else run_dir / default
    folder.mkdir(parents=True, exist_ok=True)
    if len(pairs) > 1:
        figures, not_drawn = draw_fleet(rec, metrics, data, pairs, folder)
        warnings += not_drawn
    else:
        figures = write_figures(data, folder)
    metrics_json = folder / "metrics.json"
    metrics_json.write_text(json.dumps(finite(metrics), indent=2, allow_nan=False) + "\n")
    html = folder / "report.html"
    html.write_text(render_html(metrics, rec.metadata.scenario_toml, figures, warnings,
                                data.title, data.scenario), encoding="utf-8")
    return Report(out=folder, html=html, metrics_json=metrics_json, figures=tuple(figures),
                  metrics=metrics, warnings=tuple(warnings))
