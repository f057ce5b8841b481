"""`dqpid report` of a 3-DOF run (quadrotor-3dof: v_x, v_z, w_z) knows its DOFs from the MCAP
alone and draws, tabulates and summarises all three."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.image import imread

from dqpid.analysis.report import build_report
from dqpid.analysis.trace import summarize_run
from tests.analysis.recordings import record, scenario

THREE = ["v_x", "v_z", "w_z"]


def test_a_three_dof_recording_reports_every_dof(tmp_path: Path) -> None:
    sc = scenario("quadrotor-3dof", steps=25)
    result = record(tmp_path / "run.mcap", sc)
    record(tmp_path / "husky" / "run.mcap", scenario("husky", steps=5))
    two = build_report(tmp_path / "husky")
    rep = build_report(tmp_path / "run.mcap")
    for key in ("iae", "rmse", "settling_time_s", "overshoot"):
        assert list(rep.metrics["metrics"][key]) == THREE
    # The same numbers as the run in memory: the DOFs' names came with the recording.
    expected = summarize_run(sc, result.trace.arrays(), baseline=None, wall_time_s=0.0,
                             version="")
    assert rep.metrics["metrics"]["iae"] == pytest.approx(expected["metrics"]["iae"], rel=1e-12)
    assert list(rep.metrics["agent"]["depth_reached_s_per_dof"]) == THREE
    assert rep.metrics["agent"]["gain_names"][2:4] == ["k_p[v_z]", "k_i[v_z]"]
    html = rep.html.read_text()
    for name in THREE:
        assert f"{name} filtered" in html and f"{name} IAE filtered" in html
    # One panel per DOF: three panels are half as tall again as the Husky's two.
    for figure in ("tracking.png", "gains.png"):
        height = imread(rep.out / figure).shape[0]
        assert height == pytest.approx(1.5 * imread(two.out / figure).shape[0], abs=2), figure


def test_a_comparison_of_three_dof_runs_has_a_column_per_dof() -> None:
    from dqpid.analysis.compare import aggregate, markdown_table
    from dqpid.inprocess import run_inprocess

    runs = [run_inprocess(scenario("quadrotor-3dof", steps=3)).summary for _ in range(2)]
    table = markdown_table(aggregate({"recommended": runs, "fixed-initial": runs}))
    head, rule, *rows = table.splitlines()
    assert head.startswith("| variant | IAE v_x | IAE v_z | IAE w_z | RMSE v_x | RMSE v_z |")
    assert "settling v_x / v_z / w_z [s]" in head
    assert rule.count("---") == head.count("|") - 1 == 10
    assert rows[1].endswith("| 1.00 / 1.00 / 1.00 | – |")  # fixed-initial against itself
