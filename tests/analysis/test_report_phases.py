"""Per-phase metrics of recorded runs: recomputed from the messages, and shown by `dqpid report`.

A phase is the interval between two plant changes the run reached (dqpid.analysis.metrics). Here
they are recomputed with none of that code: from each PlantState's tick number, the scenario's
change times and the tick period, in decimal arithmetic.
"""

from __future__ import annotations

import json
import math
from decimal import Decimal
from itertools import pairwise
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from dqpid.analysis.from_recording import summary_from_recording
from dqpid.cli import main
from dqpid.schemas.plant import PlantChange
from dqpid.schemas.scenario import load_scenario
from tests.analysis.recordings import ROOT, raw_messages, record, scenario

# 12 s is a tick's start, 21.05 s lies inside the tick that starts at 21.0 s (so the change
# applies at 21.1 s), and the 30-s run never reaches 400 s.
CHANGES = (PlantChange(t_s=12.0, kind="friction", value=0.5),
           PlantChange(t_s=21.05, kind="payload", value=0.2),
           PlantChange(t_s=400.0, kind="torque_derate", value=0.8))
DT = Decimal("0.1")
SCHEDULE = ROOT / "scenarios" / "husky-schedule.toml"  # a friction change at 400 s


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """A 30-step Husky run with the plant changes above, recorded, and its in-process summary."""
    sc = scenario(steps=30)
    sc = msgspec.structs.replace(sc, plant=msgspec.structs.replace(sc.plant, changes=CHANGES))
    folder = tmp_path_factory.mktemp("phases")
    return folder, record(folder / "run.mcap", sc).summary


def _expected_phases(path: Path, changes: tuple[PlantChange, ...] = CHANGES,
                     ) -> dict[str, list[dict[str, Any]]]:
    """Phases from the recorded PlantStates alone: a change at t applies at tick ceil(t / T)."""
    states = sorted((m for _, schema, m in raw_messages(path) if schema == "dqpid.PlantState"),
                    key=lambda m: m["tick"])
    ticks = np.array([s["tick"] for s in states])
    first = {math.ceil(Decimal(str(c.t_s)) / DT) for c in changes}
    edges = [int(ticks[0]), *sorted(k for k in first if ticks[0] < k <= ticks[-1]),
             int(ticks[-1]) + 1]
    ref = np.array([s["ref"] for s in states])
    out: dict[str, list[dict[str, Any]]] = {}
    for key, signal in (("metrics", "y_filt"), ("metrics_raw", "y_raw")):
        e = ref - np.array([s[signal] for s in states])
        out[key] = []
        for a, b in pairwise(edges):
            rows = e[(ticks >= a) & (ticks < b)]
            out[key].append({
                "t0_s": float(a * DT), "t1_s": float(b * DT),
                "iae": {n: float(np.sum(np.abs(rows[:, d])) * 0.1)
                        for d, n in enumerate(("v_x", "w_z"))},
                "rmse": {n: float(np.sqrt(np.mean(rows[:, d] ** 2)))
                         for d, n in enumerate(("v_x", "w_z"))}})
    return out


def _assert_phases(actual: list[dict[str, Any]], expected: list[dict[str, Any]]) -> None:
    assert [(p["t0_s"], p["t1_s"]) for p in actual] == [(p["t0_s"], p["t1_s"]) for p in expected]
    for got, want in zip(actual, expected, strict=True):
        assert set(got) == {"t0_s", "t1_s", "iae", "rmse"}
        for key in ("iae", "rmse"):
            assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-15), (got, want)


def test_phases_equal_a_recomputation_from_the_recorded_messages(
    run: tuple[Path, dict[str, Any]],
) -> None:
    folder, inprocess = run
    expected = _expected_phases(folder / "run.mcap")
    assert [(p["t0_s"], p["t1_s"]) for p in expected["metrics"]] == [
        (0.0, 12.0), (12.0, 21.1), (21.1, 30.0)]  # 400 s was not reached: no boundary
    recorded = summary_from_recording(folder / "run.mcap")  # what dqpid run's summary is built by
    for key in ("metrics", "metrics_raw"):
        _assert_phases(inprocess[key]["phases"], expected[key])
        assert recorded[key]["phases"] == inprocess[key]["phases"]  # sim and run: identical
        # the phases add up to the whole run
        for dof in ("v_x", "w_z"):
            total = sum(p["iae"][dof] for p in inprocess[key]["phases"])
            assert total == pytest.approx(inprocess[key]["iae"][dof], rel=1e-12)


def test_report_shows_the_phases_in_metrics_json_page_and_console(
    run: tuple[Path, dict[str, Any]], capsys: pytest.CaptureFixture[str],
) -> None:
    folder, inprocess = run
    assert main(["report", str(folder)]) == 0
    out = capsys.readouterr().out
    metrics = json.loads((folder / "report" / "metrics.json").read_text())
    for key in ("metrics", "metrics_raw"):
        assert metrics[key]["phases"] == inprocess[key]["phases"]
    phases = metrics["metrics"]["phases"]
    lines = [line.split() for line in out.splitlines()]
    for label, unit in (("RMSE", []), ("IAE", ["[m", "|", "rad]"])):  # the IAE's own unit
        for p, span in zip(phases, ("0–12", "12–21.1", "21.1–30"), strict=True):
            assert [label, span, "s", f"{p[label.lower()]['v_x']:.4f}",
                    f"{p[label.lower()]['w_z']:.4f}", *unit] in lines, (label, span, out)
    page = (folder / "report" / "report.html").read_text()
    for text in ("Per plant phase (3)", "friction 0.5 at 12 s", "payload 0.2 at 21.05 s",
                 "Not reached by this run: torque_derate 0.8 at 400 s",
                 f"{phases[1]['iae']['w_z']:.3f}"):
        assert text in page, text


def test_a_run_without_reached_changes_prints_no_phase_lines(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    """One phase repeats the whole-run rows: the console leaves it out, the JSON keeps it."""
    out = tmp_path / "sim"
    assert main(["sim", str(SCHEDULE), "--steps", "3",
                 "--quiet", "--out", str(out)]) == 0
    assert "per plant phase" not in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    (phase,) = summary["metrics"]["phases"]
    assert (phase["t0_s"], phase["t1_s"]) == (0.0, 3.0)
    assert phase["iae"] == summary["metrics"]["iae"]


@pytest.mark.slow
def test_sim_of_husky_schedule_past_its_friction_change_reports_two_phases(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    """End to end, in process: 420 steps cross the friction change at 400 s."""
    out = tmp_path / "sim"
    assert main(["sim", str(SCHEDULE), "--steps", "420",
                 "--record", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "IAE 0–400 s" in printed and "IAE 400–420 s" in printed
    summary = json.loads((out / "summary.json").read_text())
    expected = _expected_phases(out / "run.mcap", load_scenario(SCHEDULE).plant.changes)
    for key in ("metrics", "metrics_raw"):
        assert [(p["t0_s"], p["t1_s"]) for p in expected[key]] == [(0.0, 400.0), (400.0, 420.0)]
        _assert_phases(summary[key]["phases"], expected[key])
    assert main(["report", str(out)]) == 0
    assert "IAE 400–420 s" in capsys.readouterr().out
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    assert metrics["metrics"]["phases"] == summary["metrics"]["phases"]
