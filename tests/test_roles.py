"""A run's hub with per-role rules: each user publishes only its own rows of the topic table.

A Zenoh router session (as `dqpid run` opens it) with `role_rules` and a users file; clients
log in as plant0, agent0 and the observer and try keys of other roles. What the rules deny
never reaches the hub's own subscriber. "Never" is decided by a round trip on the same link
after the puts (a liveliness query the rules allow): the hub handles one link's messages in
order, so every put was judged before the reply came.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from dqpid import topics
from dqpid.bus import free_tcp_port, loopback, open_session, zenoh_config
from dqpid.bus.roles import role_rules
from dqpid.errors import BusError

RUN = "r1"
USERS = {"plant0": ("plant", "plant0"), "agent0": ("agent", "agent0"),
         "replay0": ("replay", "replay0"), "supervisor": ("supervisor", "supervisor0")}


@pytest.fixture
def hub(tmp_path: Path) -> Iterator[tuple[str, list[str]]]:
    users = tmp_path / "users.txt"
    users.write_text("".join(f"{u}:pw-{u}\n" for u in [*USERS, "observer"]))
    endpoint = loopback(free_tcp_port())
    rules = role_rules(USERS, RUN, observers=["observer"])
    got: list[str] = []
    with open_session(zenoh_config("router", [endpoint], [], credentials_file=str(users),
                                   access_control=rules)) as session:
        sub = session.declare_subscriber(topics.everything(RUN),
                                         lambda s: got.append(topics.relative(str(s.key_expr),
                                                                              RUN)))
        yield endpoint, got
        sub.undeclare()


def client(endpoint: str, user: str) -> zenoh.Config:
    return zenoh_config("client", [], [endpoint], user=user, password=f"pw-{user}")


def put_all(session: zenoh.Session, keys: list[str]) -> None:
    for key in keys:
        session.put(key, b"x")
    list(session.liveliness().get(topics.alive_all(RUN), timeout=5.0))  # the round trip


def test_each_role_publishes_only_its_own_keys(hub: tuple[str, list[str]]) -> None:
    endpoint, got = hub
    with open_session(client(endpoint, "plant0")) as plant:
        put_all(plant, [topics.plant_step(RUN, "plant1"), topics.plant_step(RUN, "plant0"),
                        topics.plant_state(RUN, "plant0"), topics.control(RUN),
                        topics.agent_gains(RUN, "agent0"),
                        topics.lifecycle(RUN, "agent", "agent0"),
                        topics.lifecycle(RUN, "plant", "plant0")])
    assert got == ["plant/plant0/step", "plant/plant0/state", "lifecycle/plant/plant0"]
    got.clear()
    with open_session(client(endpoint, "agent0")) as agent:
        put_all(agent, [topics.plant_step(RUN, "plant0"), topics.agent_gains(RUN, "agent1"),
                        topics.agent_gains(RUN, "agent0"), topics.agent_status(RUN, "agent0"),
                        topics.control(RUN), topics.meta(RUN), topics.replay_stats(RUN),
                        topics.heartbeat(RUN, "agent", "agent0")])
    assert got == ["agent/agent0/gains", "agent/agent0/status", "heartbeat/agent/agent0"]
    got.clear()
    with open_session(client(endpoint, "observer")) as observer:
        put_all(observer, [topics.agent_gains(RUN, "agent0"), topics.control(RUN),
                           topics.lifecycle(RUN, "agent", "agent0")])
    assert got == []
    with open_session(client(endpoint, "supervisor")) as supervisor:
        put_all(supervisor, [topics.control(RUN), topics.meta(RUN),
                             topics.plant_step(RUN, "plant0")])
    assert got == ["control", "meta"]


def test_an_agent_queries_the_replay_only_in_its_own_name(hub: tuple[str, list[str]]) -> None:
    endpoint, _ = hub
    asked: list[str] = []
    with open_session(client(endpoint, "replay0")) as replay, \
            open_session(client(endpoint, "agent0")) as agent:
        queryable = replay.declare_queryable(
            topics.replay_sample_all(RUN),
            lambda q: (asked.append(str(q.key_expr)), q.reply(q.key_expr, b"ok")))
        # the declaration reaches the router on its own time: ask until the replay answers
        # (the event), then ask in another agent's name
        deadline, own = time.monotonic() + 30.0, []
        while not own and time.monotonic() < deadline:
            own = [r for r in agent.get(topics.replay_sample(RUN, "agent0"), timeout=1.0)
                   if r.ok is not None]
        other = list(agent.get(topics.replay_sample(RUN, "agent1"), timeout=5.0))
        queryable.undeclare()
    assert len(own) == 1
    assert all(r.ok is None for r in other)
    assert set(asked) == {topics.replay_sample(RUN, "agent0")}  # never agent1's


def test_a_session_without_credentials_cannot_join(hub: tuple[str, list[str]]) -> None:
    endpoint, _ = hub
    with pytest.raises(BusError), open_session(zenoh_config("client", [], [endpoint])):
        pass
    with pytest.raises(BusError), open_session(zenoh_config("client", [], [endpoint],
                                                            user="agent0", password="wrong")):
        pass


def test_unknown_kinds_and_clashing_users_are_refused() -> None:
    with pytest.raises(BusError, match="no service kind"):
        role_rules({"x": ("robot", "robot0")}, RUN)
    with pytest.raises(BusError, match="distinct"):
        role_rules({"x": ("plant", "plant0")}, RUN, observers=["x"])
