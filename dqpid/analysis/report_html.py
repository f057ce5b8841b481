"""The one-page report.html: warnings, metrics tables, figures, recording facts, run metadata
(the learner's section: report_learner.py).

Figures are referenced by relative path (they sit beside the page), so the folder can be moved
or copied as a whole. Every recorded string is escaped: the page shows a recording's contents,
it never runs them.
"""

from __future__ import annotations

import datetime as dt
import json
import re
from html import escape
from pathlib import Path
from typing import Any

from dqpid.analysis.figures import CAPTIONS
from dqpid.analysis.report_cells import counts, num, table, tuned_dofs, unit
from dqpid.analysis.report_learner import agent_table
from dqpid.plants.autotune import autotune_span_text
from dqpid.schemas.plant import CHANGE_DUE_EPS_S, PlantChange
from dqpid.schemas.scenario import Scenario

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 1.5em auto; color: #222; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
.warn { background: #fff3cd; border: 1px solid #e0b000; padding: 0.6em 1em; }
.note { color: #555; font-size: 0.85em; max-width: 900px; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.8em; }
"""

_ROWS = (  # (label, key in the metrics dictionary, decimals, unit of a v_*, unit of a w_*)
    ("RMSE, whole run", "rmse", 4, "m/s", "rad/s"),
    ("RMSE, last 25 %", "rmse_final", 4, "m/s", "rad/s"),
    ("IAE = ∫|e| dt, whole run", "iae", 3, "m", "rad"),
    ("IAE, last 25 %", "iae_final", 3, "m", "rad"),
    ("settling time (mean over that DOF's set-point steps; unsettled: the segment's length)",
     "settling_time_s", 2, "s", "s"),
    ("set-point steps settled", "settled_fraction", 2, "fraction", "fraction"),
    ("overshoot (mean over the set-point steps of that DOF)", "overshoot", 3,
     "fraction of the step", "fraction of the step"),
)


def autotune_note(summary: dict[str, Any]) -> str:
    """The relay prefix the run began with, as the console summary says it ("" if none)."""
    autotune = summary.get("autotune")
    if not autotune:
        return ""
    return f"<p>{escape(autotune_span_text(autotune['t1_s']))}.</p>"


def tracking_table(summary: dict[str, Any]) -> str:
    """Per-DOF metrics on the filtered and the raw signal."""
    m, raw, dofs = summary["metrics"], summary["metrics_raw"], tuned_dofs(summary)
    header = ["metric"] + [f"{n} filtered" for n in dofs] + [f"{n} raw" for n in dofs]
    rows = []
    for label, key, digits, *units in _ROWS:  # decimals no finer than the quantity means
        shown = dict.fromkeys(unit(units, n) for n in dofs)
        rows.append([f"{escape(label)} [{escape(' | '.join(shown))}]"]
                    + [num(m[key][n], digits) for n in dofs]
                    + [num(raw[key][n], digits) for n in dofs])
    both = [["mean Euclidean distance ‖x_ref − x‖ [mixed units]",
             num(m["mean_euclidean"]), num(raw["mean_euclidean"])],
            ["Mahalanobis, the original's figure (see note) [-]",
             num(m["mahalanobis_original"]), num(raw["mahalanobis_original"])]]
    together = "metric of both DOFs together" if len(dofs) == 2 else "metric of all DOFs together"
    return (table(header, rows) + table([together, "filtered", "raw"], both)
            + segment_table(summary)
            + f"<p class='note'>{escape(summary['mahalanobis_note'])}</p>"
            + "<p class='note'>Settling and overshoot of the raw signal count its sensor noise: "
              "one noisy tick outside the band keeps a step unsettled, and one past the set point "
              "is overshoot. The filtered columns are what the PID and the learner act on.</p>")


def fleet_table(summary: dict[str, Any]) -> str:
    """Every recorded plant/agent pair of a fleet, whole-run IAE and what was recorded."""
    plants = summary.get("plants")
    if not plants:
        return ""
    dofs = tuned_dofs(summary)
    header = (["plant / agent"] + [f"IAE {n}" for n in dofs]
              + ["ticks recorded / expected", "skipped foreign", "final gains"])
    rows = []
    for pid, p in plants.items():
        iae = p.get("metrics", {}).get("iae", {})
        gains = ", ".join(f"{g:.3g}" for g in p.get("final_gains", []))
        rows.append([escape(f"{pid} / {p['agent']}")] + [num(iae.get(n)) for n in dofs]
                    + [f"{num(p['recording']['ticks_recorded'])} / "
                       f"{num(p['recording']['ticks_expected'])}",
                       num(p.get("skipped_foreign")), escape(gains or "—")])
    shown = escape(f"{summary['plant_id']} / {summary['agent_id']}")
    if all("figures" in p for p in plants.values()):  # every pair drawn
        return (f"<h2>Fleet ({len(plants)} pairs)</h2>{table(header, rows)}"
                f"{side_by_side(plants, dofs)}<p class='note'>The tables above the fleet's are of "
                f"{shown}; the figures below are of every pair, each file named with its plant "
                f"id; <code>dqpid report RUN --plant ID</code> draws one pair alone.</p>")
    return (f"<h2>Fleet ({len(plants)} pairs)</h2>{table(header, rows)}<p class='note'>The "
            f"figures and the tables above are of {shown}; <code>dqpid report RUN --plant "
            f"ID</code> draws another pair.</p>")


def side_by_side(plants: dict[str, Any], dofs: list[str]) -> str:
    """The filtered tracking metrics of every pair, one column each."""
    header = ["metric (filtered)"] + [escape(f"{pid} / {p['agent']}") for pid, p in plants.items()]
    rows = []
    for label, key, digits, *units in _ROWS:
        for name in dofs:
            rows.append([f"{escape(label)}, {name} [{escape(unit(units, name))}]"]
                        + [num(p["metrics"].get(key, {}).get(name), digits)
                           for p in plants.values()])
    return table(header, rows)


def segment_table(summary: dict[str, Any]) -> str:
    """Per set-point segment metrics of the filtered signal (folded: runs can have many)."""
    rows, dofs = [], tuned_dofs(summary)
    for seg in summary["metrics"]["segments"]:
        row = [num(seg["t_start_s"], 1), num(seg["duration_s"], 1)]
        for n in dofs:
            m = seg[n]
            row += [num(m["ref"], 3), num(m["rmse"]), num(m["iae"], 3)]
            if m.get("stepped", True):
                row += [num(m["settling_time_s"], 2), num(m["overshoot"], 3)]
            else:  # segments start when any DOF's set point changes
                row += ["no step", "no step"]
        rows.append(row)
    header = ["start [s]", "length [s]"] + [
        f"{n} {what}" for n in dofs
        for what in ("set point", "RMSE", "IAE", "settling [s]", "overshoot")]
    return (f"<details><summary>Per set-point segment ({len(rows)}; filtered signal, "
            f"settling '—' = never settled; 'no step': that DOF's set point did not change "
            f"there)</summary>{table(header, rows)}</details>")


def phase_table(summary: dict[str, Any], changes: tuple[PlantChange, ...]) -> str:
    """IAE and RMSE per plant phase, filtered and raw, with the plant changes that start each."""
    phases, raw = summary["metrics"].get("phases", []), summary["metrics_raw"].get("phases", [])
    starts: list[list[str]] = [[] for _ in phases]
    unreached: list[str] = []
    for c in sorted(changes, key=lambda c: c.t_s):
        text = f"{c.kind} {c.value_text} at {c.t_s:g} s"
        # the phase beginning with the first tick whose start reaches the change's time
        i = next((i for i, p in enumerate(phases) if p["t0_s"] >= c.t_s - CHANGE_DUE_EPS_S),
                 None)
        (unreached if i is None else starts[i]).append(text)
    rows, dofs = [], tuned_dofs(summary)
    for p, r, begun in zip(phases, raw, starts, strict=True):
        row = [escape("; ".join(begun)) or "—", num(p["t0_s"], 1), num(p["t1_s"], 1)]
        for n in dofs:
            row += [num(p["iae"][n], 3), num(r["iae"][n], 3), num(p["rmse"][n]),
                    num(r["rmse"][n])]
        rows.append(row)
    header = ["plant changes at the start", "from [s]", "to [s]"] + [
        f"{n} {what}" for n in dofs
        for what in ("IAE filtered", "IAE raw", "RMSE filtered", "RMSE raw")]
    note = ("A phase starts with the run and at each plant change the run reached, with the "
            "first tick whose start reaches the change's time (when the plant applies it).")
    if unreached:
        note += f" Not reached by this run: {'; '.join(unreached)}."
    return (f"<h3>Per plant phase ({len(rows)})</h3>{table(header, rows)}"
            f"<p class='note'>{escape(note)}</p>")


def recording_section(summary: dict[str, Any], warnings: list[str] | tuple[str, ...]) -> str:
    rec = summary["recording"]
    written = rec.get("recorder_counts") or {}
    rows = [[escape(t), num(n), num(written.get(t)) if written else "— (unfinished)"]
            for t, n in sorted(rec["messages_per_topic"].items())]
    html = table(["channel", "messages read", "recorder wrote"], rows)
    facts = [["complete (footer present)", num(rec["complete"])],
             ["bytes lost after the last intact record", num(rec["lost_bytes"])],
             ["dropped by the recorder", counts(rec["dropped"])],
             ["rejected by services (summed)", counts(summary["rejected"])],
             ["undecodable messages", counts(rec["undecodable"])],
             ["plants recorded", escape(", ".join(rec.get("plants", [])))],
             ["parts", escape(", ".join(Path(p).name for p in rec["parts"]))]]
    html += table(["recording", "value"], facts)
    services = [[escape(k), num(v.get("state")), num(v.get("exit_code")),
                 num(v.get("starts")), num(v.get("stops")),
                 escape("; ".join(v.get("events", ())) or "—"),
                 escape(json.dumps(v.get("rejected", {}))),
                 escape(json.dumps(v["counters"]) if v.get("counters") else v.get("detail", "")),
                 num(v.get("heartbeats")), num(v.get("longest_silence_s"))]
                for k, v in sorted(summary["services"].items())]
    if services:
        html += table(["service", "final state", "exit code", "processes started",
                        "stops reported", "restarts came to", "rejected", "counters",
                        "heartbeats", "longest silence [s]"], services)
    else:
        html += ("<p class='note'>No service reported in this recording (a `dqpid sim "
                 "--record` run has none: plant and learner run in one process).</p>")
    return html


def metadata_table(summary: dict[str, Any]) -> str:
    run = summary["run"]
    started = (dt.datetime.fromtimestamp(run["wall_t_ns"] / 1e9, dt.UTC).isoformat(
        timespec="seconds") if run["wall_t_ns"] else "—")
    rows = [["run id", escape(run["run_id"])], ["scenario", escape(run["scenario_name"])],
            ["seed", num(run["seed"])], ["started (UTC)", escape(started)],
            ["git revision", escape(run["git_revision"] or "—")],
            ["schema version", f"{run['schema_version']} (reader {run['reader_schema_version']})"],
            ["simulated time [s]", num(summary["sim_time_s"])],
            ["wall time, plant clock span [s]", num(summary.get("wall_time_s"))]]
    rows += [[f"version of {escape(k)}", escape(v)] for k, v in sorted(run["versions"].items())]
    return table(["run", "value"], rows)


def _caption(name: str) -> str:
    """A figure's caption; a fleet's (tracking-plant1.png) begins with its plant id."""
    m = re.fullmatch(r"(\w+)-(plant\d+)\.png", name)
    return f"{m[2]}: {CAPTIONS.get(m[1] + '.png', '')}" if m else CAPTIONS.get(name, "")


def render_html(summary: dict[str, Any], scenario_toml: str, figures: list[Path],
                warnings: list[str], title: str, scenario: Scenario) -> str:
    """The whole page as a string."""
    warn = "".join(f"<p class='warn'>⚠ {escape(w)}</p>" for w in warnings)
    figs = "".join(f"<figure><img src='{escape(p.name)}' alt='{escape(p.stem)}'><figcaption>"
                   f"{escape(_caption(p.name))}</figcaption></figure>" for p in figures)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>DQPID report: {escape(title)}</title>
<style>{_STYLE}</style></head><body>
<h1>DQPID report: {escape(title)}</h1>{warn}
<h2>Tracking metrics ({escape(summary.get("plant_id", "plant0"))})</h2>{autotune_note(summary)}
{tracking_table(summary)}
{phase_table(summary, scenario.plant.changes)}
<h2>Learner ({escape(summary.get("agent_id", "agent0"))})</h2>{agent_table(summary, scenario)}
{fleet_table(summary)}
<h2>Figures</h2>{figs}
<h2>Recording</h2>{recording_section(summary, warnings)}
<h2>Run metadata</h2>{metadata_table(summary)}
<h2>Scenario (as recorded)</h2><pre>{escape(scenario_toml)}</pre>
</body></html>
"""
