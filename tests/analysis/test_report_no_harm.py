"""`dqpid report` of a run started from the relay autotune with the no-harm guard: the page
says what the console summary says (the relay span, the guard's counts per sub-learner, the
incumbent and autotune gains), from the MCAP file alone; a run without them shows none. And
the sim's progress lines of that run: the sim time counts the prefix."""

from __future__ import annotations

import contextlib
import json
import re
import shutil
from html import unescape
from pathlib import Path
from typing import Any

import msgspec
import pytest

from dqpid.cli import main
from dqpid.schemas.scenario import load_scenario, scenario_to_toml, with_overrides
from tests.analysis.recordings import ROOT, record, scenario

SPAN = "autotune relay experiment 0–80 s (counted in the IAE); learning time starts at 80 s"


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    """`dqpid sim --record` of 40 quadrotor steps from the autotune with the guard (short
    segments, so that it decides within the run): the report's folder holding run.mcap alone,
    the run's summary.json and what the sim printed."""
    base = with_overrides(load_scenario(ROOT / "scenarios" / "quadrotor.toml"), steps=40)
    sc = msgspec.structs.replace(base, agent=msgspec.structs.replace(
        base.agent, initial_gains="autotune", no_harm=True, nh_eval=4, nh_measure=1,
        nh_window=1, nh_change_measure=1))
    folder = tmp_path_factory.mktemp("guarded")
    (folder / "guarded.toml").write_text(scenario_to_toml(sc))
    out, log = folder / "sim", folder / "stdout.txt"
    with log.open("w") as f, contextlib.redirect_stdout(f):  # module scope: no capsys
        assert main(["sim", str(folder / "guarded.toml"), "--record", "--out", str(out)]) == 0
    alone = folder / "alone"  # the recording without the files the sim wrote beside it
    alone.mkdir()
    shutil.copy(out / "run.mcap", alone / "run.mcap")
    return alone, json.loads((out / "summary.json").read_text()), log.read_text()


def _tables(page: str) -> list[list[list[str]]]:
    """Every table of the page: rows of cell texts (the header row first)."""
    return [[[unescape(re.sub(r"<[^>]+>", "", c))
              for c in re.findall(r"<t[hd][^>]*>(.*?)</t[hd]>", row)]
             for row in re.findall(r"<tr>(.*?)</tr>", t)]
            for t in re.findall(r"<table>(.*?)</table>", page)]


def _table(page: str, first_head: str) -> list[list[str]]:
    (found,) = [t for t in _tables(page) if t[0][0] == first_head]
    return found


def test_the_guard_did_something_in_the_run(guarded: tuple[Path, dict[str, Any], str]) -> None:
    _, summary, _ = guarded
    guard = summary["agent"]["no_harm"]
    assert sum(map(sum, (guard[k] for k in ("reverts", "promotions", "restores")))) > 0
    assert guard["incumbent"] != summary["autotune"]["gains"]  # it kept other gains


def test_the_report_shows_the_guard_and_the_autotune_as_summary_json_has_them(
    guarded: tuple[Path, dict[str, Any], str],
) -> None:
    alone, summary, printed = guarded
    assert main(["report", str(alone)]) == 0
    metrics = json.loads((alone / "report" / "metrics.json").read_text())
    assert metrics["agent"]["no_harm"] == summary["agent"]["no_harm"]
    assert metrics["autotune"] == summary["autotune"]
    page = (alone / "report" / "report.html").read_text(encoding="utf-8")
    assert SPAN in unescape(page) and SPAN in printed  # worded as the console says it

    guard = summary["agent"]["no_harm"]
    rows = _table(page, "no-harm guard")
    assert rows[0][1:3] == ["learner of v_x", "learner of w_z"]
    assert {r[0]: [int(c) for c in r[1:3]] for r in rows[1:]} == {
        k: guard[k] for k in ("reverts", "promotions", "restores", "changes")}

    gains = _table(page, "gain")
    head = gains[0]
    columns = {"incumbent (no-harm guard, at the end)": guard["incumbent"],
               "autotune (relay, ZN)": summary["autotune"]["gains"],
               "final (last step)": summary["agent"]["final_gains"]}
    assert [r[0] for r in gains[1:]] == ["k_p[v_x]", "k_i[v_x]", "k_p[w_z]", "k_i[w_z]"]
    for name, expected in columns.items():
        shown = [float(r[head.index(name)]) for r in gains[1:]]
        assert shown == pytest.approx(expected, abs=5e-5), name


def test_a_run_without_guard_or_autotune_shows_neither(tmp_path: Path) -> None:
    record(tmp_path / "run.mcap", scenario("husky", steps=3))
    assert main(["report", str(tmp_path)]) == 0
    page = (tmp_path / "report" / "report.html").read_text(encoding="utf-8")
    assert "no-harm guard" not in page and "incumbent" not in page
    assert "autotune" not in page and "learning time starts" not in page
    assert [t[0][0] for t in _tables(page)].count("gain") == 1


def test_sim_progress_says_the_sim_time_and_where_learning_time_starts(
    guarded: tuple[Path, dict[str, Any], str],
) -> None:
    _, summary, printed = guarded
    lines = [ln for ln in printed.splitlines() if ln.startswith("  step ")]
    assert len(lines) == 10 and lines[-1].startswith(
        "  step    40/40 (sim time 120 s; learning time starts at 80 s)  reward ")
    assert summary["sim_time_s"] == 120.0  # 80 s of relay prefix, then 40 learning steps
    assert lines[0].startswith("  step     4/40 (sim time 84 s; learning time starts at 80 s)")
