"""The replay service as a real process on 127.0.0.1: agents, store-then-draw, restart, hostile
input."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from pathlib import Path

import msgspec
import msgspec.structs as ms
import pytest

from dqpid import topics
from dqpid.bus import Subscription, open_session, request
from dqpid.core.replay import ReplayBuffer
from dqpid.errors import BusError
from dqpid.schemas.messages import (
    MAX_BATCH,
    GainCommand,
    ReplayStats,
    SampleReply,
    SampleRequest,
    Transition,
    encode_message,
)
from tests.services.replay.replay_helpers import transition, wait_queryable, wait_stats
from tests.services.service_harness import Hub, Lifecycles, Spawn, peer_config

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
FAST = ("--stats-interval-s", "0.1")


def capacity(tmp_path: Path, per_source: int) -> tuple[str, str]:
    """--scenario FILE for a scenario whose agents keep `per_source` transitions each."""
    path = tmp_path / f"capacity-{per_source}.toml"
    path.write_text(f'name = "replay-service-test"\n[plant]\nkind = "husky"\n'
                    f"[agent]\nreplay_capacity = {per_source}\n")
    return "--scenario", str(path)


@pytest.fixture
def stats(hub: Hub) -> Iterator[Subscription[ReplayStats]]:
    with Subscription(hub.session, topics.replay_stats(hub.run), ReplayStats) as sub:
        yield sub


def ask(session: object, run: str, req: SampleRequest, key: str | None = None) -> SampleReply:
    """The request on its learner's key (or on `key`)."""
    return request(session, key or topics.replay_sample(run, req.learner_id),  # type: ignore[arg-type]
                   req, SampleReply, timeout_s=20.0)


def store(session: object, run: str, source: str, transitions: list[Transition]) -> SampleReply:
    """Store transitions without drawing (n = 0), as one request."""
    return ask(session, run, SampleRequest(learner_id=source, n=0, seed=0,
                                           store=tuple(transitions)))


def run_agent(hub: Hub, agent: str, steps: int, capacity: int, errors: list[str]) -> None:
    """Store and sample in one request every step, like a lockstep agent; record mismatches."""
    local: ReplayBuffer[Transition] = ReplayBuffer(capacity)
    try:
        with open_session(peer_config(hub)) as session:
            wait_queryable(session, hub.run, agent)
            for k in range(steps):
                t = transition(agent, k)
                local.append(t)
                seed = 1000 * k + 17
                reply = ask(session, hub.run, SampleRequest(
                    learner_id=agent, n=6, seed=seed, scope="own", cer=True, store=(t,)))
                if list(reply.transitions) != local.sample(6, seed, True):
                    errors.append(f"{agent} step {k}: got {[t.seq for t in reply.transitions]}")
            fleet = ask(session, hub.run, SampleRequest(learner_id=agent, n=10, seed=3))
            if len(fleet.transitions) != 10 or len(set(fleet.transitions)) != 10:
                errors.append(f"{agent}: scope all gave {fleet.transitions}")
    except Exception as exc:  # reported by the test thread
        errors.append(f"{agent}: {type(exc).__name__}: {exc}")


def test_two_agents_store_and_sample_at_once(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, stats: Subscription[ReplayStats],
    tmp_path: Path,
) -> None:
    proc = spawn("replay", *capacity(tmp_path, 15), *FAST)
    lifecycles.wait_for("replay", "ready", proc=proc)
    errors: list[str] = []
    threads = [threading.Thread(target=run_agent, args=(hub, a, 30, 15, errors))
               for a in ("agent0", "agent1")]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=45)
    assert errors == [] and not any(th.is_alive() for th in threads)
    final = wait_stats(stats, lambda s: s.inserted == 60, "60 inserted")
    assert final.stored == 30 and final.per_source == {"agent0": 15, "agent1": 15}
    assert final.rejected == 0
    proc.signal(signal.SIGTERM)
    assert proc.wait(15.0) == 0


def test_a_request_stores_before_it_draws_and_only_in_its_own_name(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, stats: Subscription[ReplayStats]
) -> None:
    proc = spawn("replay", *FAST)
    lifecycles.wait_for("replay", "ready", proc=proc)
    wait_queryable(hub.session, hub.run, "a1")
    assert store(hub.session, hub.run, "a1", [transition("a1", k) for k in range(10)]).stored == 10
    newest = transition("a1", 10)
    reply = ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=4, seed=9, scope="own",
                                                     cer=True, store=(newest,)))
    assert reply.stored == 11 and newest in reply.transitions  # stored first, then drawn
    # a1's request on a2's key: refused whole (the key is what access control binds).
    with pytest.raises(BusError, match=r"error reply.*'a1' must query on its own key"):
        ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=0, seed=0,
                                                store=(transition("a1", 11),)),
            key=topics.replay_sample(hub.run, "a2"))
    final = wait_stats(stats, lambda s: s.rejected == 1, "the refused request")
    assert final.stored == 11 and final.rejected_by_reason == {"source_mismatch": 1}


def test_a_restart_recovers_what_was_persisted(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, stats: Subscription[ReplayStats],
    tmp_path: Path,
) -> None:
    args = ("--data-dir", str(tmp_path / "replay"), *capacity(tmp_path, 30), *FAST)
    first = spawn("replay", *args)
    lifecycles.wait_for("replay", "ready", proc=first)
    sent = [transition("a1", k) for k in range(50)]
    wait_queryable(hub.session, hub.run, "a1")
    for k in range(0, 50, 10):
        store(hub.session, hub.run, "a1", sent[k:k + 10])
    wait_stats(stats, lambda s: s.persisted == 50, "50 persisted")
    first.signal(signal.SIGKILL)
    first.wait(10.0)
    lifecycles.clear()
    second = spawn("replay", *args)
    ready = lifecycles.wait_for("replay", "ready", proc=second)
    assert ready.detail == "recovered 50 transitions"
    assert "recovered 50 transitions" in second.stderr()
    after = wait_stats(stats, lambda s: s.recovered == 50, "the recovered count")
    assert after.stored == 30 and after.per_source == {"a1": 30} and after.inserted == 0
    local: ReplayBuffer[Transition] = ReplayBuffer(30)
    for t in sent:
        local.append(t)
    wait_queryable(hub.session, hub.run, "a1")
    for seed in (1, 2, 3):
        reply = ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=8, seed=seed,
                                                        scope="own"))
        assert list(reply.transitions) == local.sample(8, seed, False)
    store(hub.session, hub.run, "a1", [sent[49], transition("a1", 50)])
    final = wait_stats(stats, lambda s: s.inserted == 1 and s.rejected == 1, "one more insert")
    assert final.rejected_by_reason == {"duplicate": 1} and final.persisted in (50, 51)


def hostile_requests(hub: Hub) -> None:
    key = topics.replay_sample(hub.run, "a1")
    good = transition("a1", 0)

    def request_of(**fields: object) -> bytes:
        return encode_message(SampleRequest(learner_id="a1", n=0, seed=0, **fields))  # type: ignore[arg-type]

    declined = [  # undecodable: finalized at once without a reply
        b"\xc1\xc1",
        b"\x93\x01\x02 not a message",
        bytes(range(256)) * 4,
        msgspec.msgpack.encode({"type": "SampleRequest", "learner_id": "a1", "n": 4,
                                "seed": 1, "scope": "fleet"}),
        encode_message(SampleReply(learner_id="a1", transitions=(), stored=0)),
        encode_message(GainCommand(agent_id="a1", plant_id="p1", step=0, gains=(), t_ns=0)),
        request_of(store=(ms.replace(good, y=(float("nan"), 0.0)),)),
        request_of(store=tuple(transition("a1", k) for k in range(MAX_BATCH + 1))),
    ]
    for payload in declined:
        assert list(hub.session.get(key, payload=payload, timeout=10.0)) == []
    # Another learner's transition in a1's request: not stored, the draw still answered.
    assert ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=0, seed=0,
                                                   store=(transition("a2", 0),))).stored == 0
    with pytest.raises(BusError, match=r"error reply.*'a1' must query on its own key"):
        ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=0, seed=0, store=(good,)),
            key=topics.replay_sample(hub.run, "a2"))
    with pytest.raises(BusError, match=r"error reply.*n=500 exceeds the 'own' capacity 100"):
        ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=500, seed=1, scope="own"))


def test_hostile_input_is_counted_and_valid_requests_still_answered(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, stats: Subscription[ReplayStats],
    tmp_path: Path,
) -> None:
    proc = spawn("replay", *capacity(tmp_path, 100), *FAST)
    lifecycles.wait_for("replay", "ready", proc=proc)
    wait_queryable(hub.session, hub.run, "a1")
    hostile_requests(hub)
    reply = ask(hub.session, hub.run, SampleRequest(
        learner_id="a1", n=3, seed=4, scope="own",
        store=tuple(transition("a1", k) for k in range(5))))
    local: ReplayBuffer[Transition] = ReplayBuffer(100)
    for k in range(5):
        local.append(transition("a1", k))
    assert list(reply.transitions) == local.sample(3, 4, False)
    # A periodic ReplayStats may go out between the last reject and the valid request: wait
    # for one that has seen both.
    final = wait_stats(stats, lambda s: s.rejected == 11 and s.inserted > 0,
                       "11 rejects and the inserts")
    assert final.rejected_by_reason == {
        "malformed": 3, "wrong_type": 2, "non_finite": 1, "oversized": 1, "out_of_range": 1,
        "source_mismatch": 2, "n_too_large": 1,
    }
    assert final.inserted == 5 and proc.popen.poll() is None
