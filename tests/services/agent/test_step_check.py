"""Which StepResults an agent takes: the next of its plant's, never beyond the run."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from dqpid.services.agent.step_check import REALTIME_SLACK, step_reject, steps_possible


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
