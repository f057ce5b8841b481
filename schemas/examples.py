"""One valid, realistic instance of every wire message, for tests and documentation.

Shipped with the package so that service tests (and other helpers' fakes) can build messages
without repeating every field. `example_messages()` covers every member of `Message`; a test
checks that, so a new message type cannot be added without an example.
"""

from __future__ import annotations

from dqpid.schemas.messages import (
    AgentStatus,
    GainCommand,
    Heartbeat,
    Hint,
    Lifecycle,
    Message,
    PlantState,
    Refinement,
    ReplayStats,
    RunControl,
    RunMetadata,
    SampleReply,
    SampleRequest,
    StepResult,
    Transition,
)

_GAINS = (1.02, 1.90, 0.29, 1.90)


def example_transition(seq: int = 0, source: str = "a1") -> Transition:
    return Transition(
        source=source, seq=seq, y=(0.1, -0.05), ref=(0.33, 0.5), gains=_GAINS,
        reward=(0.71,), y_next=(0.2, 0.1), ref_next=(0.33, 0.5), excited=(True, True),
        hints=(Hint(table=0, action=4, next_table=1, use_a=True),),
    )


def example_plant_state(tick: int = 0, plant_id: str = "p1") -> PlantState:
    return PlantState(
        plant_id=plant_id, tick=tick, t_ns=tick * 100_000_000, wall_t_ns=1_700_000_000_000_000_000,
        ref=(0.33, 0.5), y_raw=(0.31, 0.47), y_filt=(0.30, 0.45), u=(0.4, 0.6),
        x_m=0.01 * tick, y_m=0.002 * tick, z_m=0.13, yaw_rad=0.05 * tick, gains=_GAINS,
    )


def example_messages(run_id: str = "r1") -> tuple[Message, ...]:
    """One instance of every message type, in the order of `MESSAGE_TYPES`."""
    t = example_transition()
    return (
        example_plant_state(),
        StepResult(
            plant_id="p1", step=1, t_ns=1_000_000_000, y=(0.3, 0.45), ref=(0.33, 0.5),
            ref_step=(0.33, 0.5), e_start=(0.33, 0.5), e_ticks=((0.2, 0.3), (0.03, 0.05)),
        ),
        GainCommand(agent_id="a1", plant_id="p1", step=1, gains=_GAINS, t_ns=1_000_000_000),
        AgentStatus(
            agent_id="a1", step=1, reward=(0.71,), epsilon=(0.3,), depth=(1,), max_depth=(1,),
            tables=(2,), centroids=(3,), actions=(4,), gains=_GAINS,
            refinements=(Refinement(learner=0, parent=0, child=1, depth=1, centre=_GAINS),),
            skipped_foreign=2, t_ns=1_000_000_000,
        ),
        t,
        SampleRequest(learner_id="a1", n=32, seed=7, scope="all", cer=True,
                      store=(t, example_transition(1))),
        SampleReply(learner_id="a1", transitions=(t,), stored=2),
        ReplayStats(stored=2, capacity=10_000, inserted=2, served=1, per_source={"a1": 2}),
        Heartbeat(service="agent", id="a1", seq=3),
        Lifecycle(service="agent", id="a1", state="ready", detail="tables loaded"),
        RunControl(action="start", run_id=run_id),
        RunMetadata(
            run_id=run_id, scenario_toml='name = "husky"\n', seed=1234, scenario_name="husky",
            versions={"dqpid": "0.1.0"}, git_revision="0123abc",
        ),
    )
