"""What the supervisor takes from the bus: reports in their own names, "done" confirmed."""

from __future__ import annotations

from dqpid import topics
from dqpid.schemas.messages import AgentStatus, Heartbeat, Lifecycle
from dqpid.services.supervisor.watch import Watch

RUN = "r1"


def done(sid: str = "agent0") -> Lifecycle:
    return Lifecycle(service="agent", id=sid, state="stopping", detail="done")


def status(step: int, sid: str = "agent0") -> AgentStatus:
    return AgentStatus(agent_id=sid, step=step, reward=(0.0,), epsilon=(0.1,), depth=(0,),
                       max_depth=(0,), tables=(1,), centroids=(1,), actions=(0,),
                       gains=(1.0,) * 4)


def test_done_counts_only_once_the_agents_own_status_reached_the_last_step() -> None:
    watch = Watch(steps=400)
    watch.on_status(status(50), topics.agent_status(RUN, "agent0"))
    watch.on_lifecycle(done(), topics.lifecycle(RUN, "agent", "agent0"))
    assert watch.done == set()  # a "done" at step 50 of 400 is held, not taken
    watch.on_status(status(400), topics.agent_status(RUN, "agent0"))
    assert watch.done == {"agent/agent0"}
    assert watch.unconfirmed() == 0 and watch.rejects.snapshot() == {}


def test_a_done_never_confirmed_is_counted_when_the_run_ends() -> None:
    watch = Watch(steps=400)
    watch.on_lifecycle(done(), topics.lifecycle(RUN, "agent", "agent0"))
    assert watch.unconfirmed() == 1
    assert watch.done == set() and watch.rejects.snapshot() == {"unconfirmed_done": 1}


def test_reports_on_another_services_key_are_refused_and_counted() -> None:
    watch = Watch(steps=400)
    watch.on_status(status(400), topics.agent_status(RUN, "agent0"))
    watch.on_lifecycle(done(), topics.lifecycle(RUN, "plant", "plant0"))  # plant0 as agent0
    watch.on_status(status(10, "agent1"), topics.agent_status(RUN, "agent0"))
    watch.on_heartbeat(Heartbeat(service="plant", id="plant0", seq=1),
                       topics.heartbeat(RUN, "agent", "agent0"))
    assert watch.done == set() and "agent1" not in watch.last_status
    assert "plant/plant0" not in watch.last_beat
    assert watch.rejects.snapshot() == {"key_mismatch": 3}


def test_a_status_beyond_the_runs_steps_is_refused() -> None:
    watch = Watch(steps=400)
    assert not watch.on_status(status(10**9), topics.agent_status(RUN, "agent0"))
    assert watch.last_status == {} and watch.rejects.snapshot() == {"beyond_steps": 1}
