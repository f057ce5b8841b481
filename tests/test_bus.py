"""The bus helpers against real Zenoh: two peer sessions in this process on 127.0.0.1.

Multicast scouting is off and each test gets its own port, so parallel runs never meet. Every
session is closed by its with-block; every wait has a deadline.
"""

from __future__ import annotations

import json
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec.structs as ms
import pytest
import zenoh

from dqpid import topics
from dqpid.bus import (
    TLS_CA_ENV,
    TLS_MUTUAL_ENV,
    LivelinessWatch,
    Publisher,
    QueryServer,
    Subscription,
    TlsFiles,
    declare_alive,
    env_tls,
    free_tcp_port,
    loopback,
    open_session,
    request,
    wait_alive,
    zenoh_config,
)
from dqpid.errors import BusError
from dqpid.schemas.examples import example_messages, example_plant_state, example_transition
from dqpid.schemas.messages import (
    GainCommand,
    Message,
    PlantState,
    RunControl,
    SampleReply,
    SampleRequest,
    encode_message,
    tag_of,
)

RUN = "r1"
Pair = tuple[zenoh.Session, zenoh.Session]


def eventually(cond: Callable[[], object], what: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s} s: {what}")
        time.sleep(0.01)


@pytest.fixture
def pair() -> Iterator[Pair]:
    """(listener, connector), connected to each other."""
    endpoint = loopback(free_tcp_port())
    with open_session(zenoh_config(listen=[endpoint])) as a, \
            open_session(zenoh_config(connect=[endpoint])) as b:
        eventually(lambda: a.info.peers_zid() and b.info.peers_zid(), "peers connected")
        yield a, b


def test_config_has_explicit_endpoints_and_no_multicast() -> None:
    cfg = zenoh_config(listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"],
                       user="alice", password="pw")
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7448"]
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "alice"
    assert json.loads(zenoh_config(multicast_scouting=True)
                      .get_json("scouting/multicast/enabled")) is True
    with pytest.raises(BusError, match="both user and password"):
        zenoh_config(user="alice")
    with pytest.raises(BusError, match=r"not a Zenoh endpoint among \['foo'\]"):
        zenoh_config(connect=["foo"])


def test_a_session_that_cannot_listen_is_a_bus_error() -> None:
    endpoint = loopback(free_tcp_port())
    with open_session(zenoh_config(listen=[endpoint])), \
            pytest.raises(BusError, match="cannot open"), \
            open_session(zenoh_config(listen=[endpoint])):
        pass


def _topic_for(msg: Message) -> str:
    keys = {
        "PlantState": topics.plant_state(RUN, "p1"), "StepResult": topics.plant_step(RUN, "p1"),
        "GainCommand": topics.agent_gains(RUN, "a1"), "AgentStatus": topics.agent_status(RUN, "a1"),
        "ReplayStats": topics.replay_stats(RUN),
        "Heartbeat": topics.heartbeat(RUN, "agent", "a1"),
        "Lifecycle": topics.lifecycle(RUN, "agent", "a1"), "RunControl": topics.control(RUN),
        "RunMetadata": topics.meta(RUN),
    }
    return keys[tag_of(type(msg))]


PUBSUB = [m for m in example_messages(RUN)
          if tag_of(type(m)) not in ("Transition", "SampleRequest", "SampleReply")]


@pytest.mark.parametrize("msg", PUBSUB, ids=lambda m: type(m).__name__)
def test_pub_sub_round_trip(pair: Pair, msg: Message) -> None:
    a, b = pair
    key = _topic_for(msg)
    with Subscription(a, key, type(msg)) as sub, Publisher(b, key) as pub:
        assert pub.wait_matched(10.0)
        pub.put(msg)
        got = sub.inbox.get(timeout=10.0)
    assert (got.key, got.message) == (key, msg)
    assert got.received_wall_ns > 0 and sub.rejects.total() == 0


def test_publisher_enforces_the_table(pair: Pair) -> None:
    _, b = pair
    with Publisher(b, topics.heartbeat(RUN, "agent", "a1")) as beat:
        assert beat.congestion_control == zenoh.CongestionControl.DROP
    with Publisher(b, topics.plant_state(RUN, "p1")) as pub, \
            pytest.raises(BusError, match="carries PlantState, not GainCommand"):
        pub.put(GainCommand(agent_id="a1", plant_id="p1", step=0, gains=(), t_ns=0))
    with pytest.raises(BusError, match="query key"):
        Publisher(b, topics.replay_sample(RUN, "a1"))
    with pytest.raises(BusError, match="not a DQPID topic"):
        Publisher(b, "dqpid/r1/somewhere")


def test_rejected_payloads_are_counted_not_raised(pair: Pair) -> None:
    a, b = pair
    key = topics.plant_state(RUN, "p1")
    good = example_plant_state(tick=5)
    with Subscription(a, key, PlantState) as sub, Publisher(b, key) as pub:
        assert pub.wait_matched(10.0)
        b.put(key, b"\xc1 not msgpack")
        pub.put(ms.replace(good, yaw_rad=float("nan")))
        b.put(key, encode_message(GainCommand(agent_id="a1", plant_id="p1", step=0, gains=(),
                                              t_ns=0)))
        pub.put(good)
        # Samples are decoded as the loop takes them: the three rejects come before `good`.
        assert sub.inbox.get(timeout=10.0).message == good
    assert sub.rejects.snapshot() == {"malformed": 1, "non_finite": 1, "wrong_type": 1}
    assert sub.inbox.empty()


def test_a_full_channel_holds_back_the_sender_and_loses_nothing(pair: Pair) -> None:
    a, b = pair
    key = topics.plant_state(RUN, "p1")
    n = 300
    with Subscription(a, key, PlantState, stream=True, capacity=2) as sub, Publisher(b, key) as pub:
        assert pub.wait_matched(10.0)
        for tick in range(n):
            pub.put(example_plant_state(tick))
        time.sleep(0.2)  # the channel overflows long before the loop reads
        ticks = [sub.inbox.get(timeout=30.0).message.tick for _ in range(n)]
    assert ticks == list(range(n))
    assert sub.rejects.total() == 0


def test_a_waited_subscription_wakes_on_its_samples_pushed_ones_and_timeouts(pair: Pair) -> None:
    a, b = pair
    key, ctl_key = topics.agent_gains(RUN, "a1"), topics.control(RUN)
    cmd = GainCommand(agent_id="a1", plant_id="p1", step=3, gains=(1.0,), t_ns=0)
    with Subscription(a, key, GainCommand, wait=True) as sub, \
            Subscription(a, ctl_key, RunControl, inbox=sub.inbox) as ctl, \
            Publisher(b, key) as pub, Publisher(b, ctl_key) as ctl_pub, \
            Subscription(b, key, GainCommand) as spy:
        t0 = time.monotonic()
        with pytest.raises(queue.Empty):
            sub.inbox.get(timeout=0.1)  # the bell ends the wait in Zenoh's channel
        assert time.monotonic() - t0 >= 0.1
        assert pub.wait_matched(10.0) and ctl_pub.wait_matched(10.0)
        b.put(key, b"\xc1 not msgpack")
        pub.put(cmd)
        assert sub.inbox.get(timeout=10.0).message == cmd
        stop = RunControl(run_id=RUN, action="stop")
        threading.Timer(0.05, lambda: ctl_pub.put(stop)).start()
        assert sub.inbox.get(timeout=10.0).message == stop  # a pushed sample rings the bell
        # The bell (an empty payload) never leaves its session: another subscriber of the key
        # sees only the real command (and would count an empty payload as malformed).
        assert spy.inbox.get(timeout=10.0).message == cmd
        with pytest.raises(queue.Empty):
            spy.inbox.get(timeout=0.2)
    assert sub.rejects.snapshot() == {"malformed": 1} and ctl.rejects.total() == 0
    assert spy.rejects.snapshot() == {"malformed": 1}  # b's own malformed put, not a bell
    with pytest.raises(BusError, match="not both"):
        Subscription(a, key, GainCommand, wait=True, stream=True)


def test_fast_stream_with_block_arrives_complete_and_in_order(pair: Pair) -> None:
    a, b = pair
    key = topics.plant_state(RUN, "p1")
    n = 5000
    with Subscription(a, key, PlantState) as sub, Publisher(b, key) as pub:
        assert pub.congestion_control == zenoh.CongestionControl.BLOCK
        assert pub.wait_matched(10.0)
        for tick in range(n):
            pub.put(example_plant_state(tick))
        ticks = [sub.inbox.get(timeout=30.0).message.tick for _ in range(n)]
    assert ticks == list(range(n))
    assert sub.rejects.total() == 0


def _serve(server: QueryServer[SampleRequest], stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            pending = server.inbox.get(timeout=0.05)
        except queue.Empty:
            continue
        req = pending.message
        batch = tuple(example_transition(seq=i, source=req.learner_id) for i in range(req.n))
        pending.reply(SampleReply(learner_id=req.learner_id, transitions=batch, stored=5))


def test_query_request_and_reply(pair: Pair) -> None:
    a, b = pair
    key = topics.replay_sample(RUN, "a1")
    stop = threading.Event()
    with QueryServer(a, key, SampleRequest) as server:
        worker = threading.Thread(target=_serve, args=(server, stop))
        worker.start()
        try:
            replies: list[SampleReply] = []

            def ask() -> bool:
                try:
                    replies.append(request(b, key, SampleRequest(learner_id="a2", n=2, seed=1),
                                           SampleReply, timeout_s=2.0))
                except BusError:
                    return False  # the queryable is not known to b yet
                return True

            eventually(ask, "a reply to the sample request")
            bad = GainCommand(agent_id="a1", plant_id="p1", step=0, gains=(), t_ns=0)
            with pytest.raises(BusError, match=r"without a SampleReply: .* refused it"):
                request(b, key, bad, SampleReply, timeout_s=5.0)
        finally:
            stop.set()
            worker.join(timeout=10.0)
    assert replies[0].learner_id == "a2" and replies[0].stored == 5
    assert [t.seq for t in replies[0].transitions] == [0, 1]
    assert {t.source for t in replies[0].transitions} == {"a2"}
    assert server.rejects.snapshot() == {"wrong_type": 1}


def test_query_without_queryable_is_a_bus_error_that_says_nothing_took_it(pair: Pair) -> None:
    _, b = pair
    with pytest.raises(BusError, match="no service took it"):  # at once, not after 5 s
        request(b, topics.replay_sample(RUN, "a1"), SampleRequest(learner_id="a1", n=1, seed=0),
                SampleReply, timeout_s=5.0)


def test_a_query_held_unanswered_times_out_and_says_so(pair: Pair) -> None:
    a, b = pair
    held: list[zenoh.Query] = []  # a queryable that takes the query and never answers
    key = topics.replay_sample(RUN, "a1")
    ask = SampleRequest(learner_id="a1", n=1, seed=0)
    with a.declare_queryable(key, held.append):
        def taken() -> bool:
            try:
                request(b, key, ask, SampleReply, timeout_s=1.0)
            except BusError as exc:
                return "no SampleReply within 1.0 s" in str(exc)
            return False

        eventually(taken, "a query that runs into its timeout")
        assert held
        held.clear()


def test_liveliness_tokens_are_awaited_and_their_loss_is_seen(pair: Pair) -> None:
    a, b = pair
    plant, agent = topics.alive(RUN, "plant", "p1"), topics.alive(RUN, "agent", "a1")
    with LivelinessWatch(a, topics.alive_all(RUN)) as watch:
        with declare_alive(b, RUN, "plant", "p1"):
            token = declare_alive(b, RUN, "agent", "a1")
            wait_alive(a, RUN, [plant, agent], timeout_s=10.0)
            assert watch.wait_for([plant, agent], timeout_s=10.0) == frozenset()
            with pytest.raises(BusError, match="replay"):
                wait_alive(a, RUN, [plant, topics.alive(RUN, "replay", "r0")], timeout_s=0.3)
            token.undeclare()
            eventually(lambda: agent not in watch.alive(), "agent token gone")
            assert plant in watch.alive()
        eventually(lambda: not watch.alive(), "every token gone")


def test_credentials_gate_the_connection(tmp_path: Path) -> None:
    creds = tmp_path / "credentials.txt"
    creds.write_text("alice:secret\n")
    key = topics.control(RUN)
    for password, connects in (("secret", True), ("wrong", False)):
        endpoint = loopback(free_tcp_port())
        with open_session(zenoh_config(listen=[endpoint], user="alice", password="secret",
                                       credentials_file=str(creds))) as a, \
                open_session(zenoh_config(connect=[endpoint], user="alice",
                                          password=password)) as b, \
                Subscription(a, key), Publisher(b, key) as pub:
            assert pub.wait_matched(3.0 if connects else 0.5) is connects


def test_tls_files_become_zenohs_tls_settings(tmp_path: Path) -> None:
    ca, cert, key = (tmp_path / n for n in ("ca.pem", "me.pem", "me.key"))
    for f in (ca, cert, key):
        f.write_text("PEM")
    cfg = zenoh_config("peer", ["tls/localhost:7447"], tls=TlsFiles(str(ca), str(cert),
                                                                   str(key), mutual=True))
    tls = json.loads(cfg.get_json("transport/link/tls"))
    assert (tls["root_ca_certificate"], tls["listen_certificate"], tls["listen_private_key"],
            tls["connect_certificate"], tls["connect_private_key"], tls["enable_mtls"]) == (
        str(ca), str(cert), str(key), str(cert), str(key), True)
    one_way = json.loads(zenoh_config("client", connect=["tls/h:1"], tls=TlsFiles(
        ca=str(ca))).get_json("transport/link/tls"))
    assert one_way["root_ca_certificate"] == str(ca) and not one_way["enable_mtls"]


@pytest.mark.parametrize(("tls", "message"), [
    (TlsFiles(cert="c.pem"), "both a certificate and its private key"),
    (TlsFiles(ca="ca.pem", mutual=True), "mutual TLS needs"),
    (TlsFiles(ca="/no/such/ca.pem"), "CA certificate /no/such/ca.pem: not a readable file"),
])
def test_tls_settings_that_cannot_work_are_refused_by_name(tls: TlsFiles, message: str) -> None:
    with pytest.raises(BusError, match=message):
        zenoh_config("client", connect=["tls/h:1"], tls=tls)


def test_a_tls_listener_needs_a_certificate() -> None:
    with pytest.raises(BusError, match="a tls/ listener needs a certificate"):
        zenoh_config("peer", ["tls/localhost:7447"], tls=TlsFiles(ca=__file__))
    with pytest.raises(BusError, match="a tls/ listener needs a certificate"):
        zenoh_config("router", ["tls/localhost:7447"])


def test_tls_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("DQPID_TLS_CA", "DQPID_TLS_CERT", "DQPID_TLS_KEY", TLS_MUTUAL_ENV):
        monkeypatch.delenv(name, raising=False)
    assert env_tls() is None
    monkeypatch.setenv(TLS_CA_ENV, "/etc/ca.pem")
    assert env_tls() == TlsFiles(ca="/etc/ca.pem")
    monkeypatch.setenv(TLS_MUTUAL_ENV, "yes")
    assert env_tls() == TlsFiles(ca="/etc/ca.pem", mutual=True)
    monkeypatch.setenv(TLS_MUTUAL_ENV, "false")
    assert env_tls() == TlsFiles(ca="/etc/ca.pem")
    monkeypatch.setenv(TLS_MUTUAL_ENV, "maybe")
    with pytest.raises(BusError, match="DQPID_TLS_MUTUAL must be one of"):
        env_tls()


def test_a_directory_is_no_tls_file(tmp_path: Path) -> None:
    with pytest.raises(BusError, match="not a readable file"):
        zenoh_config("client", connect=["tls/h:1"], tls=TlsFiles(ca=str(tmp_path)))


def test_free_ports_come_from_outside_the_ephemeral_range_and_are_free() -> None:
    from dqpid.bus.session import _ephemeral_range

    low, high = _ephemeral_range()
    ports = {free_tcp_port() for _ in range(20)}
    assert all(1024 <= p < low or high < p <= 65535 for p in ports)  # none a connect may take
    assert len(ports) > 1  # drawn at random, not the same one each time
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", ports.pop()))  # free, as promised


@pytest.mark.parametrize(("kernel", "drawn"), [
    ("32768\t60999\n", range(20768, 32768)),  # Linux's default: below it
    ("1024 50000", range(50001, 62001)),  # no room below: above it
    ("1024 65000", None),  # no room either side: bind(0)
])
def test_the_listen_range_avoids_the_kernels_whatever_it_is(
    kernel: str, drawn: range | None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dqpid.bus import session

    (tmp_path / "range").write_text(kernel)
    monkeypatch.setattr(session, "_PORT_RANGE_FILE", str(tmp_path / "range"))
    assert session._listen_ports() == drawn
    assert 0 < free_tcp_port() <= 65535


def test_zenoh_errors_lose_the_rust_source_location_even_inside_brackets() -> None:
    from dqpid.bus import zenoh_message

    raw = ("Can not create a new TCP listener bound to tcp/127.0.0.1:1: [127.0.0.1:1: Address "
           "already in use (os error 98) at /root/.cargo/git/x/io/zenoh-link/src/tcp.rs:61.]")
    assert zenoh_message(Exception(raw)).endswith("Address already in use (os error 98)]")
    assert zenoh_message(Exception("boom at /a/b/c.rs:3.")) == "boom"
    # Anywhere in the text, not only at its end.
    inner = "Unable to connect to any of [tls/10.0.0.1:7447]! at /r/.cargo/z/src/net.rs:12:5 (x)"
    said = zenoh_message(Exception(inner))
    assert ".rs" not in said and said.startswith("Unable to connect to any of [tls/10.0.0.1:7447]!")
    assert "stale credentials" in said and "tls/ca.pem" in said
