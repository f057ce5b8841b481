"""The fleet part of `dqpid report`: every plant/agent pair drawn, measured and listed.

A fleet's report (a recording with more than one pair, no `--plant`) draws each pair's figures
under names that carry its plant id (`tracking-plant0.png`, `tracking-plant1.png`, ...), puts
each pair's full metrics (filtered and raw, learner) in metrics.json under `plants.<plant id>`
beside what was recorded of it, and the page sets the pairs side by side. The page's first
tables stay those of plant0/agent0, as in a single-plant report, so a fleet's metrics.json
keeps the keys of a single pair's at its top level. A pair that cannot be drawn (no complete
step recorded) is a warning, not a failed report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dqpid.analysis.from_recording import is_pair_plant, summary_from_recording
from dqpid.analysis.recording import RunRecording
from dqpid.errors import RecordingError


def fleet_pairs(rec: RunRecording) -> list[str]:
    """The plant ids of the run's plant/agent pairs, in pair order (plant0, plant1, ...)."""
    from dqpid.analysis.report import recorded_plants

    return [pid for pid in recorded_plants(rec) if is_pair_plant(pid)]


def draw_fleet(rec: RunRecording, metrics: dict[str, Any], first: Any, pairs: list[str],
               folder: Path) -> tuple[list[Path], list[str]]:
    """Every pair's figures into `folder` and its metrics into metrics["plants"]; the figures
    in pair order and a warning per pair that could not be drawn. `first` is the ReportData
    already loaded (plant0's)."""
    from dqpid.analysis.figures import write_figures
    from dqpid.analysis.report import load_report_data

    figures: list[Path] = []
    warnings: list[str] = []
    for pid in pairs:
        try:
            data = first if pid == first.plant_id else load_report_data(rec, pid)
        except RecordingError as exc:
            warnings.append(f"{pid} is not drawn: {exc}")
            continue
        drawn = write_figures(data, folder, suffix=f"-{pid}")
        figures += drawn
        pair = summary_from_recording(rec, plant_id=pid)
        entry = metrics.setdefault("plants", {}).setdefault(pid, {})
        entry.update(metrics=pair["metrics"], metrics_raw=pair["metrics_raw"],
                     figures=[p.name for p in drawn])
        if "agent" in pair:
            entry["learner"] = pair["agent"]
    return figures, warnings
