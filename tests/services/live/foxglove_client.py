"""A small client of the Foxglove WebSocket protocol, for tests: what a Foxglove app does.

It connects with subprotocol foxglove.sdk.v1, reads the server's JSON ops (serverInfo,
advertise, unadvertise), subscribes to channels and decodes binary message frames (opcode 1:
u32 subscription id, u64 log time in ns, then the payload; little-endian).
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from ssl import SSLContext
from typing import Any

from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


@dataclass(frozen=True)
class Frame:
    topic: str
    log_time_ns: int
    message: Any  # decoded JSON


@dataclass
class FoxgloveClient:
    ws: ClientConnection
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # id -> advertisement
    subscribed: dict[int, str] = field(default_factory=dict)  # subscription id -> topic
    frames: list[Frame] = field(default_factory=list)

    @classmethod
    @contextmanager
    def open(cls, url: str, timeout_s: float = 30.0,
             ssl: SSLContext | None = None) -> Iterator[FoxgloveClient]:
        """Connected once the server accepts (it may not be up yet: tried until it is); a
        refusal (InvalidStatus) or a certificate it does not trust is raised at once."""
        deadline = time.monotonic() + timeout_s
        tls = {} if ssl is None else {"ssl": ssl}
        while True:
            try:  # one attempt may take all the time left: a busy server is waited for, not
                # asked again (an abandoned attempt is one more connection the gate counts)
                conn = connect(url, subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                               open_timeout=max(1.0, deadline - time.monotonic()), **tls)
                break
            # Not up yet; a certificate error (also an OSError) is an answer.
            except (ConnectionRefusedError, ConnectionResetError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        with conn as ws:
            assert ws.subprotocol == SUBPROTOCOL
            client = cls(ws)
            client.server_info = client.next_op("serverInfo")
            yield client

    def receive(self, timeout_s: float) -> bool:
        """Handle one frame; False when the server closed the connection."""
        try:
            data = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return True
        except Exception:
            return False
        if isinstance(data, bytes):
            op, sub, log_ns = _HEADER.unpack_from(data)
            assert op == MESSAGE_DATA, op
            self.frames.append(Frame(self.subscribed[sub], log_ns,
                                     json.loads(data[_HEADER.size:])))
        else:
            self._on_op(json.loads(data))
        return True

    def _on_op(self, msg: dict[str, Any]) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            self.channels.update({c["id"]: c for c in msg["channels"]})

    def next_op(self, op: str, timeout_s: float = 30.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            data = self.ws.recv(timeout=max(0.0, deadline - time.monotonic()))
            if isinstance(data, str):
                msg: dict[str, Any] = json.loads(data)
                self._on_op(msg)
                if msg["op"] == op:
                    return msg
        raise TimeoutError(f"no {op} within {timeout_s} s")

    def subscribe_new(self) -> None:
        """Subscribe to every advertised channel not yet subscribed."""
        known = set(self.subscribed.values())
        subs = []
        for cid, chan in self.channels.items():
            if chan["topic"] not in known:
                sid = len(self.subscribed) + 1
                self.subscribed[sid] = chan["topic"]
                subs.append({"id": sid, "channelId": cid})
        if subs:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
