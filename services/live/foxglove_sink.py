"""The Foxglove SDK's WebSocket server as a `dqpid.live_view.ChannelSink`.

The server (subprotocol foxglove.sdk.v1) runs in the SDK's own Rust threads; logging on a
channel never blocks the caller: a client too slow to keep up loses messages in its own queue
(the SDK's), not the run. Channels and server belong to one `foxglove.Context`, not the SDK's
process-wide default, so nothing else in the process (an MCAP sink) sees them.
"""

from __future__ import annotations

import foxglove

from dqpid.errors import LiveViewError


class FoxgloveChannel:
    def __init__(self, channel: foxglove.Channel) -> None:
        self._channel = channel

    def log(self, data: bytes, log_time_ns: int) -> None:
        self._channel.log(data, log_time=log_time_ns)


class FoxgloveSink:
    """Serves on host:port from `__enter__` to `__exit__`."""

    def __init__(self, host: str, port: int, name: str) -> None:
        self.host, self.port, self.name = host, port, name
        self.context = foxglove.Context()
        self._server: foxglove.WebSocketServer | None = None

    def __enter__(self) -> FoxgloveSink:
        try:
            self._server = foxglove.start_server(name=self.name, host=self.host, port=self.port,
                                                 context=self.context)
        except RuntimeError as exc:
            raise LiveViewError(f"cannot serve the live view on {self.host}:{self.port}: "
                                f"{exc}") from None
        self.port = self._server.port  # the one bound when 0 was asked
        return self

    def __exit__(self, *exc: object) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def channel(self, topic: str, schema_name: str, schema: bytes) -> FoxgloveChannel:
        return FoxgloveChannel(foxglove.Channel(
            topic, message_encoding="json", context=self.context,
            schema=foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema)))
