"""Shared pieces of the command line: loading a scenario with overrides, printing summaries."""

from __future__ import annotations

import json
import os
import socket
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec

from dqpid.errors import ConfigError, output_error
from dqpid.plants.autotune import autotune_span_text
from dqpid.schemas.scenario import Scenario, load_scenario, with_overrides


def scenario_with_args(
    path: str, seed: int | None, steps: int | None, preset: str | None
) -> Scenario:
    """Load a scenario file and apply the command-line overrides (validated again)."""
    scenario = load_scenario(path)
    return with_overrides(scenario, seed=seed, steps=steps, preset=preset)


def scenario_notes(scenario: Scenario) -> list[str]:
    """What a user may not mean in a valid scenario: plant changes the run never reaches, and
    the no-harm guard on random gains (printed before the run, to stderr)."""
    span = scenario.steps * scenario.step_s  # learning time, in which the changes count
    late = [c for c in scenario.plant.changes if c.t_s >= span]
    notes = []
    if late:
        what = ", ".join(f"{c.kind} {c.value_text} at {c.t_s:g} s" for c in late)
        notes.append(f"note: {len(late)} plant change(s) come after the run's {scenario.steps} "
                     f"steps ({span:g} s of learning time) and are not reached: {what}")
    if scenario.agent.no_harm and scenario.agent.initial_gains == "random":
        notes.append("note: [agent] no_harm guards the gains a run starts from (initial_gains "
                     "\"autotune\" or a list); from random gains its incumbent is no reference")
    return notes


def with_service_overrides(scenario: Scenario, **fields: object) -> Scenario:
    """A copy with [services] keys replaced where given (not None), validated again."""
    given = {k: v for k, v in fields.items() if v is not None}
    if not given:
        return scenario
    services = msgspec.to_builtins(scenario.services) | given
    return with_overrides(scenario, services=services)


def run_still_going(out: Path) -> str:
    """What says a run in `out` is still going ("" if none): its pids.json is "starting" or
    "running", written on this host, by a supervisor process that is alive and is DQPID's.

    A new run there would move the live run's files aside under it, and both would write a
    summary of the other's recording. The host and the process's command line are checked too,
    so a stale file (a crash, or a container's pid seen from another namespace) never blocks.
    """
    try:
        record = json.loads((out / "pids.json").read_text(encoding="utf-8"))
        pid, state = int(record["supervisor_pid"]), str(record["state"])
    except (OSError, ValueError, KeyError, TypeError):
        return ""
    if state not in ("starting", "running") or pid == os.getpid():
        return ""
    if record.get("host", socket.gethostname()) != socket.gethostname():
        return ""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:  # no such process (or no /proc to tell)
        return ""
    if b"dqpid" not in cmdline:
        return ""
    return f"the run {record.get('run_id', '?')} is still going there (supervisor pid {pid})"


def check_out_dir(out: Path) -> None:
    """An output folder must be a folder (or not exist yet) we can write in: say so before any
    work is done, creating nothing. A file in the way is a usage mistake (ConfigError); a
    folder that takes no file (read-only, permissions, a full disk) is the machine's
    (OutputError)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder")
    blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ConfigError(f"--out {out}: {blocking} is a file, not a folder")
    going = run_still_going(out)
    if going:
        raise ConfigError(f"--out {out}: {going}: stop it first or choose another --out")
    nearest = next(p for p in (out, *out.parents) if p.exists())  # where it would be created
    try:
        with tempfile.TemporaryFile(dir=nearest):
            pass  # a folder on a read-only file system exists, but takes no file
    except OSError as exc:
        raise output_error(f"--out {out}", exc, "cannot write there") from None


def variant_list() -> str:
    """`dqpid compare --list`: every variant with what it is, the standard set first."""
    from dqpid.analysis.compare import STANDARD_VARIANTS, SWEEP_VARIANTS

    lines = ["standard set (the default):"]
    lines += [f"  {v.name:<22} {v.about}" for v in STANDARD_VARIANTS.values()]
    lines += ["options around recommended:"]
    lines += [f"  {v.name:<22} {v.about}" for v in SWEEP_VARIANTS.values()]
    lines += ["any of them + agent overrides: e.g. recommended+grid=additive+k_step=0.5"]
    return "\n".join(lines)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write atomically (temporary file, then rename); OutputError if the disk refuses, and
    then no temporary file is left."""
    text = json.dumps(data, indent=2, allow_nan=False, default=_jsonable) + "\n"
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise output_error(path, exc) from None


def _jsonable(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def gains_text(gains: list[float], gain_param: str = "ki",
               dofs: Sequence[str] = ("v_x", "w_z")) -> str:
    """A gain vector (kp, ki[, kd] per DOF, in the order of `dofs`; kp, Ti under gain_param
    "ti") with its names."""
    per = len(gains) // len(dofs)
    names = ("kp", "Ti" if gain_param == "ti" else "ki", "kd")[:per]
    if per not in (2, 3) or len(gains) % len(dofs):
        return "[" + ", ".join(f"{g:.3f}" for g in gains) + "]"
    return "   ".join(
        f"{dof} " + " ".join(f"{n} {g:.3f}" for n, g in zip(names, gains[i * per:(i + 1) * per],
                                                              strict=True))
        for i, dof in enumerate(dofs))


def dof_header(dofs: Sequence[str]) -> str:
    """The column heads of a per-DOF table: each DOF with its unit."""
    return " " * 20 + "   ".join(f"{d} [{'m/s' if d.startswith('v') else 'rad/s'}]"
                                 for d in dofs)


def iae_unit(dofs: Sequence[str]) -> str:
    """The unit of an IAE row, per DOF (∫|e| dt of a velocity: not the column head's)."""
    return "[" + " | ".join("m" if d.startswith("v") else "rad" for d in dofs) + "]"


def _cell(x: float | str | None, spec: str = ".4f") -> str:
    if x is None:
        return f"{'—':>10}"
    return f"{x:>10}" if isinstance(x, str) else f"{x:>10{spec}}"


def _stepped(m: dict[str, Any], dof: str) -> list[dict[str, Any]]:
    """The segments in which `dof`'s set point stepped (settling is measured over these)."""
    return [s[dof] for s in m.get("segments", ()) if s[dof].get("stepped")]


def _settling_cell(m: dict[str, Any], dof: str) -> str:
    """Mean settling time, or why there is none (an unsettled segment counts as its length,
    so a mean over segments none of which settled would read as a time)."""
    steps = _stepped(m, dof)
    if steps and not any(s["settling_time_s"] is not None for s in steps):
        return _cell("unsettled")
    return _cell(m["settling_time_s"][dof], ".2f")


def _settled_cell(m: dict[str, Any], dof: str) -> str:
    steps = _stepped(m, dof)
    settled = sum(s["settling_time_s"] is not None for s in steps)
    return _cell(f"{settled} of {len(steps)}" if steps else "no step")


def _seconds(t_s: float) -> str:
    return f"{t_s:.3f}".rstrip("0").rstrip(".")


def _phase_lines(m: dict[str, Any]) -> list[str]:
    """Filtered IAE and RMSE per plant phase, when a plant change split the run (one phase
    would repeat the whole-run rows)."""
    phases = m.get("phases", ())
    if len(phases) < 2:
        return []
    lines = ["  per plant phase (a plant change the run reached starts one; filtered):"]
    for label, key in (("RMSE", "rmse"), ("IAE", "iae")):
        for p in phases:
            span = f"  {label} {_seconds(p['t0_s'])}–{_seconds(p['t1_s'])} s"
            unit = f"   {iae_unit(list(p[key]))}" if key == "iae" else ""
            lines.append(f"  {span:<17} " + "   ".join(_cell(v) for v in p[key].values())
                         + unit)
    return lines


def _learners_text(guard: dict[str, Any], dofs: list[str]) -> str:
    """Which learner each of the guard's "a / b" counts is: one per DOF (factoring per_dof)
    or one for them all (joint)."""
    n = len(guard.get("reverts", ()))
    if n == len(dofs) > 1:
        return f"per learner: {' / '.join(dofs)}"
    return "one learner, all DOFs" if n == 1 else "per learner"


def _no_harm_lines(guard: dict[str, Any] | None, param: str, dofs: list[str]) -> list[str]:
    """What the no-harm guard did, per sub-learner, and the incumbent: the best gains it
    measured, the ones to keep."""
    if not guard:
        return []
    per = " / ".join
    counts = "  ".join(f"{k} {per(str(n) for n in guard[k])}"
                       for k in ("reverts", "promotions", "restores", "changes") if k in guard)
    lines = [f"  no-harm guard     {counts} ({_learners_text(guard, dofs)})"]
    if guard.get("incumbent") is not None:  # the best gains it measured: the ones to keep
        lines.append(f"  incumbent gains   {gains_text(guard['incumbent'], param, dofs)}")
    return lines


def fleet_lines(summary: dict[str, Any]) -> list[str]:
    """A fleet's pairs, one line each: the IAE the metrics block shows for one pair only
    (a run's summary and a report's metrics.json alike)."""
    plants = summary.get("plants", {})
    if len(plants) < 2:
        return []
    lines = []
    for pid, p in plants.items():
        iae = p.get("metrics", {}).get("iae", {})
        unit = {d: iae_unit([d])[1:-1] for d in iae}
        per_dof = " ".join(f"{d} {v:.4f} {unit[d]}" for d, v in iae.items()) or "—"
        lines.append(f"  {pid}/{p['agent']}: IAE {per_dof}, "
                     f"{p.get('skipped_foreign', 0)} replayed transitions of other "
                     "learners it could not map")
    return lines


def _plant_ahead(summary: dict[str, Any], done: int) -> str:
    """A stopped run's plant may have simulated the step its last command started, which the
    learner never saw: the sim time (and the metrics) then cover one step more than `done`."""
    plants = summary.get("plants", {})
    ran = [p.get("step_results_recorded", 0) - 1 for p in plants.values()]
    return f" (the plant ran {ran[0]})" if len(ran) == 1 and ran[0] > done else ""


def format_summary(summary: dict[str, Any]) -> str:
    """A short human-readable block: the numbers a user looks at first."""
    m, raw, agent = summary["metrics"], summary["metrics_raw"], summary.get("agent", {})
    dofs = list(m["iae"])  # the tuned DOFs, in order
    param = "ti" if any("T_i" in n for n in agent.get("gain_names", [])) else "ki"
    autotune = summary.get("autotune")
    done = summary.get("steps_done")  # a run that failed or was stopped early says so
    steps = (f"{summary['steps']}" if done is None or done >= summary["steps"]
             else f"{done} of {summary['steps']}{_plant_ahead(summary, done)}")
    lines = [
        f"scenario {summary['scenario']}  seed {summary['seed']}  steps {steps}  "
        f"preset {summary.get('preset')}  baseline {summary.get('baseline') or '-'}",
        f"sim time {summary['sim_time_s']:.0f} s in {summary['wall_time_s']:.2f} s wall "
        f"({summary['sim_time_s'] / max(summary['wall_time_s'], 1e-9):.0f}x real time)",
        *([autotune_span_text(autotune["t1_s"])] if autotune else []),
        dof_header(dofs),
    ]
    if summary.get("metrics_note"):  # a recording with holes: the metrics do not cover it all
        lines.insert(2, f"metrics {summary['metrics_note']}")
    plants = summary.get("plants", {})
    if len(plants) > 1:  # the metrics below are one pair's; report_lines lists each
        pair = f"{summary.get('plant_id', 'plant0')}/{summary.get('agent_id', 'agent0')}"
        lines.insert(2, f"metrics of {pair}, one of {len(plants)} plant/agent pairs (each pair's "
                        "IAE is listed below):")
    for label, key, src in (
        ("RMSE (filtered)", "rmse", m),
        ("RMSE last 25 %", "rmse_final", m),
        ("IAE (filtered)", "iae", m),
        ("IAE (raw)", "iae", raw),
    ):
        unit = f"   {iae_unit(dofs)}" if key == "iae" else ""
        lines.append(f"  {label:<17} " + "   ".join(_cell(src[key][d]) for d in dofs) + unit)
    # Settling and overshoot are over the set-point steps (segments), not the whole run.
    lines.append(f"  {'steps settled':<17} " + "   ".join(_settled_cell(m, d) for d in dofs))
    lines.append(f"  {'settling [s] mean':<17} "
                 + "   ".join(_settling_cell(m, d) for d in dofs))
    lines.append(f"  {'overshoot [frac]':<17} "
                 + "   ".join(_cell(m["overshoot"][d], ".3f") for d in dofs))
    lines += _phase_lines(m)
    if autotune:
        lines.append(f"  autotune gains    {gains_text(autotune['gains'], param, dofs)}")
    if agent.get("final_gains") is not None:
        lines.append(f"  final gains       {gains_text(agent['final_gains'], param, dofs)}")
    lines += _no_harm_lines(agent.get("no_harm"), param, dofs)
    if "max_depth" in agent and summary.get("baseline") is None:
        lines.append(
            f"  max depth {agent['max_depth']}  tables {agent.get('tables')}  "
            f"centroids {agent.get('centroids')}"
        )
    if "reward_first_quarter" in agent:
        lines.append(
            f"  mean reward first/last quarter {agent['reward_first_quarter']:.3f} / "
            f"{agent['reward_last_quarter']:.3f}"
        )
    return "\n".join(lines)


def fail(message: str, code: int = 2) -> int:
    print(f"dqpid: {message}", file=sys.stderr)
    return code
