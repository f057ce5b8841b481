"""Checkpoint files and how a (re)started learner begins, without a bus."""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from dqpid.errors import ConfigError
from dqpid.schemas.scenario import load_scenario
from dqpid.services.agent.resume import (
    KEEP_CHECKPOINTS,
    checkpoints,
    initial_agent,
    newest_checkpoint,
    rejoin_detail,
    start_detail,
    write_checkpoint,
)

SCENARIO = load_scenario(Path(__file__).resolve().parents[3] / "scenarios" / "husky.toml")


def test_only_the_newest_checkpoints_are_kept_and_the_newest_is_found(tmp_path: Path) -> None:
    agent, _ = initial_agent(SCENARIO, "agent0", 0, False, None)
    for step in (5, 10, 15, 20, 25):
        agent.step = step
        write_checkpoint(agent, tmp_path)
    (tmp_path / "agent1-00000099.npz").write_bytes(b"")  # another learner's: not ours
    assert [s for s, _ in checkpoints(tmp_path, "agent0")] == [15, 20, 25][-KEEP_CHECKPOINTS:]
    assert newest_checkpoint(tmp_path, "agent0") == tmp_path / "agent0-00000025.npz"
    assert newest_checkpoint(tmp_path / "missing", "agent0") is None


def test_a_resume_starts_from_the_newest_checkpoint_or_fresh_without_one(tmp_path: Path) -> None:
    fresh, since = initial_agent(SCENARIO, "agent0", 0, True, tmp_path)  # nothing there yet
    assert since is None and fresh.step == 0
    assert start_detail(True, since) == "fresh (no checkpoint yet)"
    fresh.step = 50
    write_checkpoint(fresh, tmp_path)
    resumed, since = initial_agent(SCENARIO, "agent0", 0, True, tmp_path)
    assert (resumed.step, since) == (50, 50)
    assert start_detail(True, since) == "resumed at step 50"
    assert rejoin_detail(89, since, 39) == "at step 89 from its step-50 checkpoint: 39 steps of " \
                                           "learning lost"
    assert rejoin_detail(50, since, 0).endswith("no learning lost")
    assert rejoin_detail(1, None, 1) == "at step 1 as a fresh learner (no checkpoint yet): 1 " \
                                        "step of learning lost"


def test_a_checkpoint_with_other_parameters_is_refused(tmp_path: Path) -> None:
    agent, _ = initial_agent(SCENARIO, "agent0", 0, False, None)
    write_checkpoint(agent, tmp_path)
    other = msgspec.structs.replace(SCENARIO, agent=msgspec.structs.replace(SCENARIO.agent,
                                                                            gamma=0.9))
    with pytest.raises(ConfigError, match="with other parameters"):
        initial_agent(other, "agent0", 0, True, tmp_path)
