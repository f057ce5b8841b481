"""Which StepResults an agent takes: the next of its plant's, never beyond the run; when
wrong-shaped ones say the plant speaks another layout (LayoutWatch)."""

from __future__ import annotations

import msgspec
from hypothesis import given
from hypothesis import strategies as st

from dqpid.plant_protocol import LAYOUT_EVIDENCE as DOCUMENTED_EVIDENCE
from dqpid.plant_protocol import page
from dqpid.schemas.messages import StepResult
from dqpid.services.agent.step_check import (
    LAYOUT_EVIDENCE,
    REALTIME_SLACK,
    LayoutWatch,
    step_problem,
    step_reject,
    steps_possible,
)

ONE_DOF = ("v_x",)


def result(n: int, step: int = 0, ticks: int = 0) -> StepResult:
    """A StepResult with per-DOF vectors of n values (`ticks` rows of e_ticks)."""
    v = (0.1,) * n
    return StepResult(plant_id="plant0", step=step, t_ns=0, y=v, ref=v, ref_step=v, e_start=v,
                      e_ticks=(v,) * ticks)


def feed(watch: LayoutWatch, msgs: list[StepResult]) -> list[str]:
    """The watch's verdict on each message, as the agent gives them (after the shape check)."""
    return [watch.note(m, step_problem(m, len(watch.dofs))) for m in msgs]


def test_lockstep_takes_only_the_next_step() -> None:
    assert step_reject(50, 50, 400, None) == ""
    assert step_reject(51, 50, 400, None) == "future_step"
    assert step_reject(49, 50, 400, None) == "old_step"
    assert step_reject(10**9, 50, 400, None) == "beyond_steps"
    assert step_reject(400, 400, 400, None) == ""  # the last StepResult completes the run


def test_realtime_takes_what_the_plants_clock_can_have_run() -> None:
    ahead = steps_possible(elapsed_s=3.0, time_scale=1.0, step_s=1.0)
    assert ahead == 3 + REALTIME_SLACK
    assert step_reject(50 + ahead, 50, 400, ahead) == ""  # a real gap after an outage
    assert step_reject(51 + ahead, 50, 400, ahead) == "future_step"
    assert step_reject(401, 399, 400, 10**6) == "beyond_steps"


@given(k=st.integers(0, 10**12), expect=st.integers(0, 1000), steps=st.integers(1, 1000),
       ahead=st.none() | st.integers(0, 10**6))
def test_a_taken_step_is_never_old_nor_beyond_the_run(k: int, expect: int, steps: int,
                                                      ahead: int | None) -> None:
    if step_reject(k, expect, steps, ahead) == "":
        assert expect <= k <= steps
        assert k <= expect + (ahead or 0)


def test_a_plant_of_another_layout_is_named_after_its_first_results() -> None:
    watch = LayoutWatch("plant0", ONE_DOF)
    verdicts = feed(watch, [result(2)] * LAYOUT_EVIDENCE)
    assert verdicts[:-1] == [""] * (LAYOUT_EVIDENCE - 1) and watch.doubting
    assert verdicts[-1] == (
        'plant0 sends per-DOF vectors of 2 values (StepResult y, ref, ref_step, e_start); this '
        'scenario tunes 1 DOF (plant.dofs = ["v_x"]): 3 of its StepResults, none of the right '
        "shape, were rejected as wrong_shape")


def test_the_reason_names_each_field_when_their_lengths_differ() -> None:
    odd = StepResult(plant_id="plant0", step=1, t_ns=0, y=(0.0,) * 3, ref=(0.0,) * 4,
                     ref_step=(0.0,) * 2, e_start=(0.0,) * 2, e_ticks=((0.0,) * 2, (0.0,) * 5))
    (*_, why) = feed(LayoutWatch("plant0", ("v_x", "w_z")), [odd] * LAYOUT_EVIDENCE)
    assert why.startswith("plant0 sends StepResults with y of 3, ref of 4, e_ticks[1] of 5; "
                          'this scenario tunes 2 DOFs (plant.dofs = ["v_x", "w_z"])')
    # Only the rows wrong: a plant of the right vectors whose ticks are of another layout.
    rows = msgspec.structs.replace(odd, y=(0.0,) * 2, ref=(0.0,) * 2, e_ticks=((0.0,) * 3,))
    (*_, why) = feed(LayoutWatch("plant0", ("v_x", "w_z")), [rows] * LAYOUT_EVIDENCE)
    assert why.startswith("plant0 sends per-DOF vectors of 3 values (StepResult e_ticks rows)")


def test_a_realtime_plants_step_0_and_later_steps_are_one_layout() -> None:
    # Step 0 has no ticks, later steps have: the same plant, the same layout.
    msgs = [result(2, 0), result(2, 1, ticks=10), result(2, 2, ticks=10)]
    assert feed(LayoutWatch("plant0", ONE_DOF), msgs)[-1].startswith(
        "plant0 sends per-DOF vectors of 2 values (StepResult y, ref, ref_step, e_start, "
        "e_ticks rows)")


def test_one_bad_result_among_valid_ones_never_ends_the_run() -> None:
    watch = LayoutWatch("plant0", ONE_DOF)
    assert feed(watch, [result(1)]) == [""]  # the plant's first StepResult fits
    assert set(feed(watch, [result(2, 1)] * 100)) == {""}  # forged or corrupted: counted only
    assert not watch.doubting


def test_a_fitting_result_before_the_evidence_disarms_the_watch() -> None:
    watch = LayoutWatch("plant0", ONE_DOF)
    # A forger's wrong-shaped StepResults before the plant's first: the plant's own one fits.
    verdicts = feed(watch, [result(2)] * (LAYOUT_EVIDENCE - 1) + [result(1)]
                    + [result(2)] * 10)
    assert set(verdicts) == {""}


def test_results_of_changing_lengths_are_no_layout() -> None:
    # Random garbage of many lengths is not a plant that speaks one other layout.
    msgs = [result(n) for n in (2, 3, 2, 3, 4, 2, 3)]
    assert set(feed(LayoutWatch("plant0", ONE_DOF), msgs)) == {""}


@given(lengths=st.lists(st.integers(0, 8), min_size=1, max_size=30),
       fit_at=st.integers(0, 30))
def test_after_a_fitting_result_nothing_ends_the_run(lengths: list[int], fit_at: int) -> None:
    watch = LayoutWatch("plant0", ONE_DOF)
    msgs = [result(n) for n in lengths]
    msgs.insert(min(fit_at, len(msgs)), result(1))
    stop_at = next((i for i, why in enumerate(feed(watch, msgs)) if why), None)
    if stop_at is not None:  # only a streak of one wrong layout before any fit
        assert stop_at < min(fit_at, len(lengths))
        streak = msgs[stop_at - LAYOUT_EVIDENCE + 1:stop_at + 1]
        assert len({len(m.y) for m in streak}) == 1 and len(streak[0].y) != 1


def test_the_protocol_page_states_the_agents_rule() -> None:
    assert DOCUMENTED_EVIDENCE == LAYOUT_EVIDENCE
    assert f"first {LAYOUT_EVIDENCE} StepResults" in " ".join(page().split())
