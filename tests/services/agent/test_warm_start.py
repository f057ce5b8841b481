"""A fresh learner starts from StepResult 0's autotune gains, once; anything else is counted."""

from __future__ import annotations

import msgspec

from dqpid.bus import RejectCounter
from dqpid.core.agent import Agent
from dqpid.core.params import preset
from dqpid.schemas.messages import StepResult
from dqpid.services.agent.warm_start import start_from_autotune

GAINS = (1.5, 3.0, 0.7, 2.2)


def _step0(autotune_gains: tuple[float, ...]) -> StepResult:
    zeros = (0.0, 0.0)
    return StepResult(plant_id="plant0", step=0, t_ns=0, y=zeros, ref=zeros,
                      ref_step=zeros, e_start=zeros, autotune_gains=autotune_gains)


def _agent(initial: object) -> Agent:
    return Agent(msgspec.structs.replace(preset("recommended"), initial_gains=initial), seed=3)


def test_an_autotune_learner_is_centred_on_the_relay_gains() -> None:
    agent, rejects = _agent("autotune"), RejectCounter()
    start_from_autotune(agent, _step0(GAINS), rejects, "plant0")
    assert agent.root_gains.tolist() == list(GAINS)
    assert rejects.snapshot() == {}


def test_a_plant_without_autotune_is_counted_and_the_random_start_kept() -> None:
    agent, rejects = _agent("autotune"), RejectCounter()
    before = agent.root_gains.tolist()
    start_from_autotune(agent, _step0(()), rejects, "plant0")
    assert agent.root_gains.tolist() == before
    assert rejects.snapshot() == {"no_autotune": 1}


def test_other_starts_ignore_the_relay_gains() -> None:
    agent, rejects = _agent("random"), RejectCounter()
    before = agent.root_gains.tolist()
    start_from_autotune(agent, _step0(GAINS), rejects, "plant0")
    assert agent.root_gains.tolist() == before
    assert rejects.snapshot() == {}
