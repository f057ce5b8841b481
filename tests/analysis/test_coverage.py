"""Holes and duplicates in a plant's ticks: counted, named, and never silently in the metrics."""

from __future__ import annotations

from collections.abc import Callable
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dqpid.analysis.coverage import coverage_text, missing_ranges, tick_coverage, tick_ranges
from dqpid.analysis.from_recording import summary_from_recording
from dqpid.analysis.recording import RecordedMessage, read_run
from dqpid.analysis.report import build_report
from dqpid.cli_common import format_summary
from dqpid.recording import McapRecorder
from dqpid.schemas.messages import PlantState
from tests.analysis.recordings import record, scenario

STEPS, TPS = 30, 10


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """A complete 30-step recording and its in-process summary."""
    path = tmp_path_factory.mktemp("whole") / "run.mcap"
    return path, record(path, scenario(steps=STEPS)).summary


def rewrite(src: Path, dest: Path,
            edit: Callable[[RecordedMessage], list[RecordedMessage]]) -> Path:
    """`src`'s messages into a new recording, each replaced by what `edit` makes of it."""
    rec = read_run(src)
    with McapRecorder(dest, rec.metadata) as out:
        for r in rec.records:
            if r.topic.endswith("/pose"):
                continue  # the recorder writes a pose for every PlantState itself
            for kept in edit(r):
                out.write(kept.topic, kept.message, log_time_ns=kept.log_time_ns)  # type: ignore[arg-type]
    return dest


def tick(r: RecordedMessage) -> int | None:
    return r.message.tick if isinstance(r.message, PlantState) else None


@given(st.sets(st.integers(0, 60)), st.integers(0, 70))
def test_missing_ranges_cover_exactly_what_is_absent(present: set[int], expected: int) -> None:
    missing = missing_ranges(present, expected)
    flat = {t for a, b in missing for t in range(a, b + 1)}
    assert flat == set(range(expected)) - present
    assert all(a <= b for a, b in missing)
    assert all(b + 1 < c for (_, b), (c, _) in pairwise(missing))


def test_tick_ranges_join_consecutive_ticks() -> None:
    assert tick_ranges([5, 1, 2, 3, 7, 8]) == [(1, 3), (5, 5), (7, 8)]
    assert tick_ranges([]) == []


def test_a_complete_recording_says_every_tick_is_there(whole: tuple[Path, Any]) -> None:
    path, _ = whole
    rec = summary_from_recording(path)["recording"]
    assert (rec["ticks_expected"], rec["ticks_recorded"]) == (STEPS * TPS, STEPS * TPS)
    assert rec["missing_ticks"] == [] and rec["duplicate_ticks"] == 0
    assert coverage_text(rec) == f"recording: all {STEPS * TPS} ticks recorded"


def test_a_hole_in_the_middle_is_named_and_the_metrics_say_so(
    whole: tuple[Path, Any], tmp_path: Path
) -> None:
    path, _ = whole
    holed = rewrite(path, tmp_path / "run.mcap",
                    lambda r: [] if (t := tick(r)) is not None and 95 <= t <= 204 else [r])
    summary = summary_from_recording(holed)
    rec = summary["recording"]
    assert rec["ticks_expected"] == STEPS * TPS  # the StepResults after the hole attest it
    assert rec["ticks_recorded"] == STEPS * TPS - 110
    assert rec["missing_ticks"] == [[95, 204]]
    assert coverage_text(rec) == f"recording: 110 of {STEPS * TPS} ticks missing (ticks 95–204)"
    # Steps 9 and 20 are cut by the hole: the metrics cover the 18 complete steps left.
    assert summary["sim_time_s"] == pytest.approx(18 * TPS * 0.1)
    assert "computed over the 180 ticks" in summary["metrics_note"]
    assert "ticks 95–204" in summary["metrics_note"]
    assert "metrics computed over the 180 ticks" in format_summary(summary)
    report = build_report(holed, tmp_path / "report")
    hole = [w for w in report.warnings if "missing" in w]
    assert hole and "ticks 95–204" in hole[0] and "learning steps 9–20" in hole[0]
    assert not any("reached learning step" in w for w in report.warnings)  # it reached 30


def test_a_tick_recorded_twice_drops_no_step(whole: tuple[Path, Any], tmp_path: Path) -> None:
    path, expected = whole
    doubled = rewrite(path, tmp_path / "run.mcap",
                      lambda r: [r, r] if tick(r) in (42, 43) else [r])
    summary = summary_from_recording(doubled)
    assert summary["sim_time_s"] == expected["sim_time_s"] == STEPS * TPS * 0.1
    assert summary["metrics"] == expected["metrics"]
    assert summary["metrics_raw"] == expected["metrics_raw"]
    assert summary["recording"]["duplicate_ticks"] == 2
    assert summary["recording"]["missing_ticks"] == [] and "metrics_note" not in summary


def test_the_supervisors_account_extends_what_is_expected(whole: tuple[Path, Any]) -> None:
    path, _ = whole
    # The agents reported 5 steps more than the recording holds (its logger died at the end).
    rec = summary_from_recording(path, steps_done=STEPS + 5)["recording"]
    assert rec["ticks_expected"] == (STEPS + 5) * TPS
    assert rec["missing_ticks"] == [[STEPS * TPS, (STEPS + 5) * TPS - 1]]


def cut_at(path: Path, out: Path, tick: int) -> Path:
    """The recording as if it ended before `tick`: the per-tick and per-step messages from
    there on are left out (a step's are stamped with its first tick)."""
    return rewrite(path, out,
                   lambda r: [r] if r.message.__struct_config__.tag not in (
                       "PlantState", "StepResult", "AgentStatus", "GainCommand")
                   or getattr(r.message, "tick", getattr(r.message, "step", 0) * TPS) < tick
                   else [])


def test_a_recording_cut_before_the_end_expects_what_it_attests(
    whole: tuple[Path, Any], tmp_path: Path
) -> None:
    cut = cut_at(whole[0], tmp_path / "run.mcap", 120)
    rec = summary_from_recording(cut)["recording"]
    assert rec["ticks_recorded"] == 120 and rec["missing_ticks"] == []
    report = build_report(cut, tmp_path / "report")
    assert any("reached learning step 12 of the scenario's 30" in w for w in report.warnings)


def plant_states(ticks: range) -> list[PlantState]:
    zero = (0.0, 0.0)
    return [PlantState(plant_id="plant0", tick=t, t_ns=t * 100_000_000, wall_t_ns=0, ref=zero,
                       y_raw=zero, y_filt=zero, u=zero, x_m=0.0, y_m=0.0, z_m=0.0, yaw_rad=0.0,
                       gains=(1.0, 1.0, 1.0, 1.0)) for t in ticks]


@pytest.mark.parametrize("prefix", [0, 800])
def test_a_step_cut_off_by_the_stop_is_not_a_loss(prefix: int) -> None:
    # A realtime plant stopped by Ctrl-C in learning step 50 (0-based): ticks are published
    # as they run, so it recorded 8 of that step's 10 and never ran the other 2. The
    # agents (the supervisor's account) got to step 50.
    last = prefix + 50 * TPS + 7
    cov = tick_coverage(plant_states(range(last + 1)), [], [], prefix_ticks=prefix,
                        ticks_per_step=TPS, steps_done=50)
    assert (cov.expected, cov.recorded, cov.missing) == (last + 1, last + 1, ())
    assert (cov.steps_reached, cov.cut) == (50, 8)
    assert cov.as_dict()["cut_step_ticks"] == 8
    assert cov.text() == (f"recording: all {last + 1} ticks recorded; the last 8 ran in a step "
                          "cut off before its end (none lost: the rest never ran; not in the "
                          "metrics)")


def test_the_last_tick_of_a_step_completes_it() -> None:
    cov = tick_coverage(plant_states(range(50 * TPS)), [], [], prefix_ticks=0,
                        ticks_per_step=TPS, steps_done=49)  # its StepResult not heard yet
    assert (cov.expected, cov.missing, cov.steps_reached, cov.cut) == (500, (), 50, 0)
    assert cov.text() == "recording: all 500 ticks recorded"


def test_a_cut_step_does_not_hide_a_hole_before_it() -> None:
    states = [s for s in plant_states(range(508)) if not 300 <= s.tick <= 304]
    cov = tick_coverage(states, [], [], prefix_ticks=0, ticks_per_step=TPS, steps_done=50)
    assert (cov.expected, cov.recorded, cov.missing, cov.cut) == (508, 503, ((300, 304),), 8)
    assert cov.text().startswith("recording: 5 of 508 ticks missing (ticks 300–304); the last 8")


def test_the_supervisors_account_past_the_last_tick_leaves_nothing_cut() -> None:
    # The logger died in step 40; the agents went on to step 50: those ticks ran, and are lost.
    cov = tick_coverage(plant_states(range(405)), [], [], prefix_ticks=0, ticks_per_step=TPS,
                        steps_done=50)
    assert (cov.expected, cov.missing, cov.cut) == (500, ((405, 499),), 0)


def test_a_recording_stopped_in_the_middle_of_a_step_expects_only_what_ran(
    whole: tuple[Path, Any], tmp_path: Path
) -> None:
    # As a realtime stop leaves it: ticks up to 124 (5 of step 12), results up to step 12.
    cut = cut_at(whole[0], tmp_path / "run.mcap", 125)
    summary = summary_from_recording(cut)
    rec = summary["recording"]
    assert (rec["ticks_expected"], rec["ticks_recorded"]) == (125, 125)
    assert rec["missing_ticks"] == [] and rec["cut_step_ticks"] == 5
    assert "metrics_note" not in summary and summary["sim_time_s"] == pytest.approx(12.0)
