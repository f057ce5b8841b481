"""The replay service as a real process on 127.0.0.1: agents, deferral, restart, hostile input."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from pathlib import Path

import msgspec
import msgspec.structs as ms
import pytest

from dqpid import topics
from dqpid.bus import Publisher, Subscription, open_session, request
from dqpid.core.replay import ReplayBuffer
from dqpid.errors import BusError
from dqpid.schemas.messages import (
    MAX_BATCH,
    GainCommand,
    ReplayInsert,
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


def ask(session: object, run: str, req: SampleRequest) -> SampleReply:
    return request(session, topics.replay_sample(run), req, SampleReply,  # type: ignore[arg-type]
                   timeout_s=20.0)


def run_agent(hub: Hub, agent: str, steps: int, capacity: int, errors: list[str]) -> None:
    """Insert then sample every step, like a lockstep agent; record every mismatch."""
    local: ReplayBuffer[Transition] = ReplayBuffer(capacity)
    try:
        with open_session(peer_config(hub)) as session, \
                Publisher(session, topics.replay_insert(hub.run, agent)) as pub:
            assert pub.wait_matched(15.0)
            wait_queryable(session, hub.run)
            for k in range(steps):
                t = transition(agent, k)
                local.append(t)
                pub.put(ReplayInsert(source=agent, transitions=(t,)))
                seed = 1000 * k + 17
                reply = ask(session, hub.run, SampleRequest(
                    learner_id=agent, n=6, seed=seed, scope="own", min_seq=k, cer=True))
                if list(reply.transitions) != local.sample(6, seed, True):
                    errors.append(f"{agent} step {k}: got {[t.seq for t in reply.transitions]}")
            fleet = ask(session, hub.run, SampleRequest(learner_id=agent, n=10, seed=3))
            if len(fleet.transitions) != 10 or len(set(fleet.transitions)) != 10:
                errors.append(f"{agent}: scope all gave {fleet.transitions}")
    except Exception as exc:  # reported by the test thread
        errors.append(f"{agent}: {type(exc).__name__}: {exc}")


def test_two_agents_insert_and_sample_at_once(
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
    assert final.rejected == 0 and final.late == 0 and final.waiting == 0
    proc.signal(signal.SIGTERM)
    assert proc.wait(15.0) == 0


def test_a_request_before_its_insert_is_answered_after_it(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, stats: Subscription[ReplayStats]
) -> None:
    proc = spawn("replay", "--defer-timeout-s", "4", *FAST)
    lifecycles.wait_for("replay", "ready", proc=proc)
    with Publisher(hub.session, topics.replay_insert(hub.run, "a1")) as pub:
        assert pub.wait_matched(15.0)
        wait_queryable(hub.session, hub.run)
        pub.put(ReplayInsert(source="a1", transitions=tuple(transition("a1", k)
                                                            for k in range(10))))
        replies: list[SampleReply] = []
        req = SampleRequest(learner_id="a1", n=4, seed=9, scope="own", min_seq=10, cer=True)
        asker = threading.Thread(target=lambda: replies.append(ask(hub.session, hub.run, req)))
        asker.start()
        wait_stats(stats, lambda s: s.waiting == 1 and s.inserted == 10, "the request waiting")
        assert replies == []  # held while seq 10 is missing
        pub.put(ReplayInsert(source="a1", transitions=(transition("a1", 10),)))
        asker.join(timeout=20)
        assert len(replies) == 1
        assert replies[0].stored == 11 and transition("a1", 10) in replies[0].transitions
        # Never arrives: answered at the deadline with what there is, and counted late.
        late = ask(hub.session, hub.run, ms.replace(req, min_seq=99))
        assert late.stored == 11 and len(late.transitions) == 4
    final = wait_stats(stats, lambda s: s.late == 1, "one late answer")
    assert final.waiting == 0 and final.rejected == 0


def test_a_restart_recovers_what_was_persisted(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, stats: Subscription[ReplayStats],
    tmp_path: Path,
) -> None:
    args = ("--data-dir", str(tmp_path / "replay"), *capacity(tmp_path, 30), *FAST)
    first = spawn("replay", *args)
    lifecycles.wait_for("replay", "ready", proc=first)
    sent = [transition("a1", k) for k in range(50)]
    with Publisher(hub.session, topics.replay_insert(hub.run, "a1")) as pub:
        assert pub.wait_matched(15.0)
        for k in range(0, 50, 10):
            pub.put(ReplayInsert(source="a1", transitions=tuple(sent[k:k + 10])))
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
    wait_queryable(hub.session, hub.run)
    for seed in (1, 2, 3):
        reply = ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=8, seed=seed,
                                                        scope="own", min_seq=49))
        assert list(reply.transitions) == local.sample(8, seed, False)
    with Publisher(hub.session, topics.replay_insert(hub.run, "a1")) as pub:
        assert pub.wait_matched(15.0)
        pub.put(ReplayInsert(source="a1", transitions=(sent[49], transition("a1", 50))))
    final = wait_stats(stats, lambda s: s.inserted == 1 and s.rejected == 1, "one more insert")
    assert final.rejected_by_reason == {"duplicate": 1} and final.persisted in (50, 51)


def hostile_inserts(hub: Hub) -> None:
    key = topics.replay_insert(hub.run, "a1")
    good = transition("a1", 0)
    hub.session.put(key, b"\x93\x01\x02 not a message")
    hub.session.put(key, bytes(range(256)) * 4)
    hub.session.put(key, encode_message(GainCommand(agent_id="a1", plant_id="p1", step=0,
                                                    gains=(), t_ns=0)))
    hub.session.put(key, encode_message(ReplayInsert(
        source="a1", transitions=(ms.replace(good, y=(float("nan"), 0.0)),))))
    hub.session.put(key, encode_message(ReplayInsert(
        source="a1", transitions=tuple(transition("a1", k) for k in range(MAX_BATCH + 1)))))
    hub.session.put(key, encode_message(ReplayInsert(source="a2", transitions=(good,))))
    # A well-formed insert of a1's on a2's key: refused by the key, which access control binds.
    hub.session.put(topics.replay_insert(hub.run, "a2"),
                    encode_message(ReplayInsert(source="a1", transitions=(good,))))


def hostile_requests(hub: Hub) -> None:
    key = topics.replay_sample(hub.run)
    declined = [
        b"\xc1\xc1",
        msgspec.msgpack.encode({"type": "SampleRequest", "learner_id": "a1", "n": 4,
                                "seed": 1, "scope": "fleet"}),
        encode_message(SampleReply(learner_id="a1", transitions=(), stored=0)),
    ]
    for payload in declined:
        assert list(hub.session.get(key, payload=payload, timeout=10.0)) == []
    with pytest.raises(BusError, match=r"error reply.*n=500 exceeds the 'own' capacity 100"):
        ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=500, seed=1, scope="own"))


def test_hostile_input_is_counted_and_valid_requests_still_answered(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, stats: Subscription[ReplayStats],
    tmp_path: Path,
) -> None:
    proc = spawn("replay", *capacity(tmp_path, 100), *FAST)
    lifecycles.wait_for("replay", "ready", proc=proc)
    with Publisher(hub.session, topics.replay_insert(hub.run, "a1")) as pub:
        assert pub.wait_matched(15.0)
        wait_queryable(hub.session, hub.run)
        hostile_inserts(hub)
        hostile_requests(hub)
        pub.put(ReplayInsert(source="a1", transitions=tuple(transition("a1", k)
                                                            for k in range(5))))
        reply = ask(hub.session, hub.run, SampleRequest(learner_id="a1", n=3, seed=4,
                                                        scope="own", min_seq=4))
    local: ReplayBuffer[Transition] = ReplayBuffer(100)
    for k in range(5):
        local.append(transition("a1", k))
    assert list(reply.transitions) == local.sample(3, 4, False)
    # A periodic ReplayStats may go out between the last reject and the valid insert: wait for
    # one that has seen both.
    final = wait_stats(stats, lambda s: s.rejected == 11 and s.inserted > 0,
                       "11 rejects and the inserts")
    assert final.rejected_by_reason == {
        "malformed": 3, "wrong_type": 2, "non_finite": 1, "oversized": 1, "out_of_range": 1,
        "source_mismatch": 2, "n_too_large": 1,
    }
    assert final.inserted == 5 and proc.popen.poll() is None
