"""Seals: a sample without the run's seal is refused and counted; with it, delivered."""

from __future__ import annotations

import os
import queue
from collections.abc import Iterator

import pytest
import zenoh

from dqpid import topics
from dqpid.bus import (
    RUN_TOKEN_ENV,
    Publisher,
    Seal,
    Subscription,
    env_seal,
    free_tcp_port,
    loopback,
    open_session,
    zenoh_config,
)
from dqpid.errors import BusError
from dqpid.schemas.messages import RunControl, encode_message
from tests.test_bus import eventually

RUN = "r1"


def test_a_seal_binds_the_payload_the_key_and_the_token() -> None:
    seal, other = Seal.new(), Seal.new()
    mark = seal.of("k", b"payload")
    assert seal.check("k", b"payload", mark)
    assert not seal.check("k", b"payload!", mark)
    assert not seal.check("k2", b"payload", mark)  # a seal cannot move to another key
    assert not other.check("k", b"payload", mark)
    assert not seal.check("k", b"payload", None)
    assert Seal.from_hex(seal.hex()).check("k", b"payload", mark)


def test_the_token_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(RUN_TOKEN_ENV, raising=False)
    assert env_seal() is None
    monkeypatch.setenv(RUN_TOKEN_ENV, os.urandom(32).hex())
    assert env_seal() is not None
    monkeypatch.setenv(RUN_TOKEN_ENV, "not hex")
    with pytest.raises(BusError, match="hex"):
        env_seal()


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    endpoint = loopback(free_tcp_port())
    with open_session(zenoh_config(listen=[endpoint])) as a, \
            open_session(zenoh_config(connect=[endpoint])) as b:
        eventually(lambda: a.info.peers_zid() and b.info.peers_zid(), "peers connected")
        yield a, b


def test_only_sealed_control_reaches_a_sealed_subscription(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    a, b = pair
    seal, key = Seal.new(), topics.control(RUN)
    stop = RunControl(action="stop", run_id=RUN)
    with Subscription(a, key, RunControl, seal=seal) as sub, \
            Publisher(b, key, seal=seal) as sealed, Publisher(b, key) as plain, \
            Publisher(b, key, seal=Seal.new()) as foreign:
        assert sealed.wait_matched(10.0)
        plain.put(stop)  # a forger without the token
        foreign.put(stop)  # another run's token
        b.put(key, encode_message(stop), attachment=seal.of(key, b"other payload"))
        sealed.put(RunControl(action="start", run_id=RUN))
        # One sender's samples reach one subscription in order: the sealed one comes last.
        got = sub.inbox.get(timeout=10.0).message
        assert got.action == "start"
        with pytest.raises(queue.Empty):
            sub.inbox.get_nowait()
        assert sub.rejects.snapshot() == {"unsealed": 3}
