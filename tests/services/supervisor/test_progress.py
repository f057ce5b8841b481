"""The progress line: slowest agent's step, per-agent reward/depth, restarts; tty handling;
a step that does not move is said to stall."""

from __future__ import annotations

import io

import pytest

from dqpid.schemas.messages import AgentStatus
from dqpid.services.supervisor import progress
from dqpid.services.supervisor.process import describe_exit
from dqpid.services.supervisor.progress import ProgressLine, progress_text


def status(agent: str, step: int, reward: tuple[float, ...] = (0.5, 0.25)) -> AgentStatus:
    return AgentStatus(agent_id=agent, step=step, reward=reward, epsilon=(0.1, 0.1),
                       depth=(1, 3), max_depth=(1, 3), tables=(2, 4), centroids=(2, 4),
                       actions=(0, 0), gains=(1.0, 1.0, 1.0, 1.0), t_ns=0)


def test_text_names_the_slowest_step_each_agent_and_restarts() -> None:
    text = progress_text(100, 1.0, {"agent1": status("agent1", 40), "agent0": status("agent0", 42)},
                         {"agent0": 1, "replay0": 0})
    assert text == ("  step 40/100 (sim time 40 s)  agent0 reward +0.375 depth 3  "
                    "agent1 reward +0.375 depth 3  restarts agent0 1")


def test_pipe_gets_whole_lines_and_close_adds_nothing() -> None:
    out = io.StringIO()
    line = ProgressLine(10, 1.0, True, out)
    line.update({"agent0": status("agent0", 3, ())}, {}, force=True)
    line.close()
    assert out.getvalue() == "  step 3/10 (sim time 3 s)  agent0 reward   -    depth 3\n"


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_tty_rewrites_in_place_and_close_ends_the_line() -> None:
    out = Tty()
    line = ProgressLine(10, 1.0, True, out)
    line.update({"agent0": status("agent0", 10)}, {"agent0": 2}, force=True)
    line.update({"agent0": status("agent0", 9)}, {}, force=True)
    line.close()
    first = "  step 10/10 (sim time 10 s)  agent0 reward +0.375 depth 3  restarts agent0 2"
    second = "  step 9/10 (sim time 9 s)  agent0 reward +0.375 depth 3"
    assert out.getvalue() == f"\r{first}\r{second.ljust(len(first))}\n"


def test_disabled_or_empty_prints_nothing() -> None:
    out = Tty()
    ProgressLine(10, 1.0, False, out).update({"agent0": status("agent0", 1)}, {}, force=True)
    ProgressLine(10, 1.0, True, out).update({}, {}, force=True)
    assert out.getvalue() == ""


def test_exit_descriptions() -> None:
    assert describe_exit(-9) == "was killed by SIGKILL"
    assert describe_exit(1) == "exited with code 1"
    assert describe_exit(None) == "is still running"


def test_a_step_that_does_not_move_is_said_to_stall(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: now[0])
    out = io.StringIO()
    line = ProgressLine(800, 1.0, True, out)  # a pipe: a line every 5 s
    for t, step in ((101.0, 16), (105.0, 17), (108.0, 17), (111.0, 17), (116.0, 18)):
        now[0] = t
        line.update({"agent0": status("agent0", step, ())}, {})
    assert out.getvalue().splitlines() == [
        "  step 17/800 (sim time 17 s)  agent0 reward   -    depth 3",
        "  step 17/800 (sim time 17 s), no progress for 6 s  agent0 reward   -    depth 3",
        "  step 18/800 (sim time 18 s)  agent0 reward   -    depth 3",
    ]
    assert progress_text(800, 1.0, {"agent0": status("agent0", 3, ())}, {}, stalled_s=1.9) == (
        "  step 3/800 (sim time 3 s)  agent0 reward   -    depth 3")  # a short wait is no stall


def test_after_an_autotune_prefix_the_sim_time_counts_it_and_learning_time_is_said() -> None:
    # Husky with initial_gains "autotune": 80 s of relay prefix, then 300 learning steps.
    text = progress_text(300, 1.0, {"agent0": status("agent0", 300, ())}, {}, prefix_s=80.0)
    assert text == ("  step 300/300 (sim time 380 s; learning time starts at 80 s)  agent0 "
                    "reward   -    depth 3")
    out = io.StringIO()
    ProgressLine(300, 0.5, True, out, prefix_s=40.0).update(
        {"agent0": status("agent0", 10, ())}, {}, force=True)
    assert out.getvalue().startswith("  step 10/300 (sim time 45 s; learning time starts at 40 s)")
