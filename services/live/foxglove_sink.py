"""The Foxglove SDK's WebSocket server as a `dqpid.live_view.ChannelSink`.

The server (subprotocol foxglove.sdk.v1) runs in the SDK's own Rust threads; logging on a
channel never blocks the caller: a client too slow to keep up loses messages in its own queue
(the SDK's), not the run. Channels and server belong to one `foxglove.Context`, not the SDK's
process-wide default, so nothing else in the process (an MCAP sink) sees them.

Given a token, the SDK serves on an ephemeral loopback port only and a `TokenGate` on host:port
admits the viewers who show the token (over wss with `tls`); without one the SDK serves on
host:port itself, to anyone who reaches it.
"""

from __future__ import annotations

import ssl
from collections import deque

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener

from dqpid.errors import LiveViewError
from dqpid.services.live.token_gate import TOKEN_PARAM, TokenGate


class FoxgloveChannel:
    def __init__(self, channel: foxglove.Channel) -> None:
        self._channel = channel

    def log(self, data: bytes, log_time_ns: int) -> None:
        self._channel.log(data, log_time=log_time_ns)


class _Subscriptions(ServerListener):
    """The SDK's server listener: notes each channel a viewer subscribes to.

    It runs on the SDK's threads, so it only appends (deque appends are atomic); the live
    service's loop takes the topics with `FoxgloveSink.subscribed` and resends their newest
    messages (`LiveView.resend`).
    """

    def __init__(self) -> None:
        self.topics: deque[str] = deque()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.topics.append(channel.topic)


class FoxgloveSink:
    """Serves on host:port from `__enter__` to `__exit__`."""

    def __init__(self, host: str, port: int, name: str, token: str | None = None,
                 tls: ssl.SSLContext | None = None) -> None:
        self.host, self.port, self.name = host, port, name
        self.context = foxglove.Context()
        self._server: foxglove.WebSocketServer | None = None
        self.gate: TokenGate | None = None
        self._token, self._tls = token, tls
        self._subscriptions = _Subscriptions()

    def __enter__(self) -> FoxgloveSink:
        gated = self._token is not None
        host, port = ("127.0.0.1", 0) if gated else (self.host, self.port)
        try:
            self._server = foxglove.start_server(name=self.name, host=host, port=port,
                                                 context=self.context,
                                                 server_listener=self._subscriptions)
        except RuntimeError as exc:
            raise LiveViewError(f"cannot serve the live view on {host}:{port}: {exc}") from None
        if self._token is None:
            self.port = self._server.port  # the one bound when 0 was asked
            return self
        self.gate = TokenGate(self.host, self.port, self._server.port, self._token, self._tls)
        try:
            self.gate.start()
        except LiveViewError:
            self.__exit__()
            raise
        self.port = self.gate.port
        return self

    def __exit__(self, *exc: object) -> None:
        # The SDK first: its close frames still reach the viewers through the gate, so each
        # connection ends with a closing handshake (a late newcomer finds no upstream).
        if self._server is not None:
            self._server.stop()
            self._server = None
        if self.gate is not None:
            self.gate.stop()

    def subscribed(self) -> list[str]:
        """The topics viewers subscribed to since the last call (in order, repeats kept)."""
        got = self._subscriptions.topics
        return [got.popleft() for _ in range(len(got))]

    @property
    def url(self) -> str:
        """The address a viewer opens, with a placeholder where the token goes (if any)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        base = f"{'wss' if self._tls is not None else 'ws'}://{host}:{self.port}"
        return base if self._token is None else f"{base}/?{TOKEN_PARAM}=<live_token>"

    def channel(self, topic: str, schema_name: str, schema: bytes) -> FoxgloveChannel:
        return FoxgloveChannel(foxglove.Channel(
            topic, message_encoding="json", context=self.context,
            schema=foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema)))
