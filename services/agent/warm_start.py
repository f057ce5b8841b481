"""A fresh learner's warm start from the gains the plant's relay autotune found.

With `initial_gains = "autotune"` the plant runs the relay experiment before step 0 and
StepResult 0 carries the gains it gave; the learner is centred on them, as `dqpid sim` does.
"""

from __future__ import annotations

import logging

from dqpid.bus import RejectCounter
from dqpid.core.agent import Agent
from dqpid.schemas.messages import StepResult

log = logging.getLogger("dqpid.agent")


def start_from_autotune(agent: Agent, msg: StepResult, rejects: RejectCounter,
                        plant_id: str) -> None:
    """Centre `agent` on StepResult 0's autotune gains, once, if its scenario asks for it.

    A resumed learner (past step 0, or with a decision pending) keeps what it learned. A plant
    that ran no autotune is counted ("no_autotune") and the learner keeps its random gains.
    """
    if agent.params.initial_gains != "autotune" or agent.step or agent.pending:
        return
    if not msg.autotune_gains:
        rejects.add("no_autotune")
        log.warning("initial_gains is 'autotune' but %s ran no autotune: the learner starts "
                    "from its random gains", plant_id)
        return
    agent.start_from(msg.autotune_gains)
    log.info("starting from the autotune's gains %s", list(msg.autotune_gains))
