"""The live view's token gate: who shows the run's token watches, everyone else is refused.

In process, against the real Foxglove SDK server behind a `TokenGate`, with a client that
speaks the protocol (`foxglove_client`): serverInfo, advertise, subscribe, a decoded frame.
"""

from __future__ import annotations

import argparse
import json
import socket
import ssl
from pathlib import Path

import pytest
from websockets.exceptions import InvalidMessage, InvalidStatus
from websockets.sync.client import connect

from dqpid.bus.run_credentials import LIVE_TOKEN_ENV
from dqpid.errors import LiveViewError
from dqpid.services.live import token_gate
from dqpid.services.live.foxglove_sink import FoxgloveChannel, FoxgloveSink
from dqpid.services.live.service import admission
from dqpid.services.live.token_gate import check_request
from dqpid.services.supervisor.certificates import served_names, write_run_tls
from tests.services.live.foxglove_client import FoxgloveClient

pytestmark = pytest.mark.timeout(60)
TOKEN = "s3cret-Token_1"
HEAD = b"\r\nHost: h:1\r\nUpgrade: websocket\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"


@pytest.mark.parametrize(("target", "verdict", "forwarded"), [
    (f"/?token={TOKEN}", None, "/"),
    (f"/?a=1&token={TOKEN}&b=2", None, "/?a=1&b=2"),
    (f"/view?token={TOKEN}", None, "/view"),
    ("/", "no_token", ""),
    ("/?tok=x", "no_token", ""),
    ("/?token=", "wrong_token", ""),
    (f"/?token={TOKEN}x", "wrong_token", ""),
    (f"/?token={TOKEN[:-1]}", "wrong_token", ""),
    (f"/?token={TOKEN}&token={TOKEN}", "wrong_token", ""),
])
def test_the_request_line_carries_the_token_and_it_is_not_forwarded(
        target: str, verdict: str | None, forwarded: str) -> None:
    reason, head = check_request(f"GET {target} HTTP/1.1".encode() + HEAD, TOKEN)
    assert reason == verdict
    if verdict is None:
        assert head == f"GET {forwarded} HTTP/1.1".encode() + HEAD
        assert TOKEN.encode() not in head
    else:
        assert head == b""


@pytest.mark.parametrize(("protocols", "verdict"), [
    (b"foxglove.sdk.v1", None), (b"foxglove.websocket.v1, foxglove.sdk.v1", None),
    (b"foxglove.websocket.v1", "wrong_subprotocol"), (None, "wrong_subprotocol"),
])
def test_a_viewer_with_the_token_must_offer_the_sdks_subprotocol(
        protocols: bytes | None, verdict: str | None) -> None:
    offer = b"" if protocols is None else b"\r\nsec-websocket-protocol: " + protocols
    head = f"GET /?token={TOKEN} HTTP/1.1".encode() + b"\r\nHost: h:1" + offer + b"\r\n\r\n"
    assert check_request(head, TOKEN)[0] == verdict
    assert check_request(b"GET / HTTP/1.1" + offer + b"\r\n\r\n", TOKEN)[0] == \
        "no_token"  # the token is checked first


@pytest.mark.parametrize("line", [b"POST /?token=x HTTP/1.1", b"GET /?token=x", b"\xff\xfe",
                                  b"GET /\xff?token=x HTTP/1.1", b"GET a b HTTP/1.1"])
def test_a_malformed_request_is_a_bad_request(line: bytes) -> None:
    assert check_request(line + HEAD, TOKEN)[0] == "bad_request"


def watch_one(url: str, channel: FoxgloveChannel, tls: ssl.SSLContext | None = None) -> dict:
    """Connect, read serverInfo and advertise, subscribe, and decode one frame."""
    with FoxgloveClient.open(url, ssl=tls) as client:
        client.next_op("advertise")
        client.subscribe_new()
        while not client.frames:  # the subscription takes effect at the server's pace
            channel.log(json.dumps({"x": 1}).encode(), 7)
            client.receive(timeout_s=0.2)
        assert client.frames[0].message == {"x": 1} and client.frames[0].log_time_ns == 7
        return client.server_info


def refused_status(url: str, tls: ssl.SSLContext | None = None) -> int:
    with pytest.raises(InvalidStatus) as refused, FoxgloveClient.open(url, ssl=tls):
        pass
    return refused.value.response.status_code


def test_only_a_viewer_with_the_token_is_served_and_refusals_are_counted() -> None:
    with FoxgloveSink("127.0.0.1", 0, "dqpid r1", token=TOKEN) as sink:
        assert sink.gate is not None and TOKEN not in sink.url
        assert sink.url == f"ws://127.0.0.1:{sink.port}/?token=<live_token>"
        channel = sink.channel("dqpid/r1/x", "S", b'{"type": "object"}')
        base = f"ws://127.0.0.1:{sink.port}"
        assert refused_status(base) == 401
        assert refused_status(f"{base}/?token=wrong") == 401
        assert refused_status(f"{base}/?token={TOKEN[:-1]}") == 401
        assert watch_one(f"{base}/?token={TOKEN}", channel)["name"] == "dqpid r1"
        with socket.create_connection(("127.0.0.1", sink.port)) as raw:  # not HTTP at all
            raw.sendall(b"hello\r\n\r\n")
            assert raw.recv(64).startswith(b"HTTP/1.1 400")
        gate = sink.gate
    assert (gate.admitted, gate.refused) == (1, {"no_token": 1, "wrong_token": 2,
                                                  "bad_request": 1})


def closed_unanswered(sock: socket.socket) -> bool:
    """Whether the gate closed `sock` without an answer (a reset if our bytes were unread)."""
    try:
        return sock.recv(64) == b""
    except ConnectionResetError:
        return True


def test_a_silent_or_endless_request_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(token_gate, "HEAD_TIMEOUT_S", 0.5)  # not 10 s of waiting in a test
    with FoxgloveSink("127.0.0.1", 0, "dqpid r1", token=TOKEN) as sink:
        gate = sink.gate
        assert gate is not None
        with socket.create_connection(("127.0.0.1", sink.port)) as silent:
            assert closed_unanswered(silent)
            with socket.create_connection(("127.0.0.1", sink.port)) as endless:
                endless.sendall(b"GET /?token=" + b"x" * (token_gate.HEAD_LIMIT + 1))
                assert closed_unanswered(endless)
        assert gate.wait_refused(2, timeout_s=30.0)
    assert (gate.admitted, gate.refused) == (0, {"incomplete_request": 2})


def test_without_a_token_the_sdk_serves_the_address_itself() -> None:
    with FoxgloveSink("127.0.0.1", 0, "dqpid r1") as sink:
        assert sink.gate is None and sink.url == f"ws://127.0.0.1:{sink.port}"
        channel = sink.channel("dqpid/r1/x", "S", b'{"type": "object"}')
        watch_one(sink.url, channel)


def test_over_tls_a_viewer_that_trusts_the_runs_ca_is_served(tmp_path: Path) -> None:
    ca, certs = write_run_tls(tmp_path, "r1", {"live": served_names("0.0.0.0")})
    server = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    server.load_cert_chain(*certs["live"])
    trusting = ssl.create_default_context(cafile=str(ca))
    with FoxgloveSink("0.0.0.0", 0, "dqpid r1", token=TOKEN, tls=server) as sink:
        assert sink.url.startswith("wss://0.0.0.0:")
        channel = sink.channel("dqpid/r1/x", "S", b'{"type": "object"}')
        base = f"wss://127.0.0.1:{sink.port}"  # the certificate names loopback too
        watch_one(f"{base}/?token={TOKEN}", channel, trusting)
        assert refused_status(base, trusting) == 401
        untrusting = ssl.create_default_context()  # a client without the run's CA
        with pytest.raises(ssl.SSLCertVerificationError), \
                FoxgloveClient.open(f"{base}/?token={TOKEN}", ssl=untrusting):
            pass
        # Plain ws at the wss port, tried once (closed unanswered, or reset if the gate had
        # not read all of the request when it closed).
        with pytest.raises((InvalidMessage, ConnectionResetError)):
            connect(f"ws://127.0.0.1:{sink.port}/?token={TOKEN}", open_timeout=10.0).close()
        gate = sink.gate
        assert gate is not None and gate.wait_refused(3, timeout_s=30.0)
    assert gate.admitted == 1
    assert gate.refused == {"no_token": 1, "tls_handshake": 2}


def test_stopping_ends_a_connected_viewer() -> None:
    sink = FoxgloveSink("127.0.0.1", 0, "dqpid r1", token=TOKEN).__enter__()
    channel = sink.channel("dqpid/r1/x", "S", b'{"type": "object"}')
    with FoxgloveClient.open(f"ws://127.0.0.1:{sink.port}/?token={TOKEN}") as client:
        client.next_op("advertise")
        sink.__exit__()
        while client.receive(timeout_s=5.0):  # False once the connection is gone
            pass
    channel.log(b"{}", 1)  # logging after the stop reaches nobody and raises nothing


def test_a_taken_port_is_one_error() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LiveViewError, match=f"cannot serve the live view on 127.0.0.1:{port}"):
            FoxgloveSink("127.0.0.1", port, "r", token=TOKEN).__enter__()


def args(**kw: object) -> argparse.Namespace:
    return argparse.Namespace(**{"open": False, "credentials": None, "view_cert": None,
                                 "view_key": None, **kw})


def test_who_must_show_a_token(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(LIVE_TOKEN_ENV, raising=False)
    assert admission(args(), "127.0.0.1") == (None, None)  # loopback: as any loopback port
    assert admission(args(), "localhost") == (None, None)
    assert admission(args(open=True), "0.0.0.0") == (None, None)  # --insecure's choice
    with pytest.raises(LiveViewError, match="needs the run's live token"):
        admission(args(), "0.0.0.0")
    monkeypatch.setenv(LIVE_TOKEN_ENV, TOKEN)
    assert admission(args(), "10.0.0.5") == (TOKEN, None)
    with pytest.raises(LiveViewError, match="cannot load the live view's certificate"):
        admission(args(view_cert="/nonexistent.pem", view_key="/nonexistent.key"), "10.0.0.5")
