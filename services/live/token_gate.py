"""The live view's door beyond loopback: a TCP proxy that lets in only who shows the token.

The Foxglove SDK's server has no hook to refuse a client, and a browser cannot set a header
on a WebSocket, so the token travels in the URL (`ws://HOST:PORT/?token=...`, which the
Foxglove app passes to the browser's WebSocket unchanged). The SDK serves on an ephemeral
loopback port; this gate listens on the address asked for, reads each connection's HTTP
upgrade request, compares its `token` (constant time) and then either answers 401 and closes,
or forwards the request (without the token, so the SDK never sees or logs it) and splices the
bytes both ways until either side closes. With TLS it terminates wss here, with the run's
certificate, and the SDK behind it speaks plain ws on loopback (the SDK could serve wss itself,
`tls_cert`/`tls_key`, but then the gate would see only ciphertext).

Invariants:
- Nothing reaches the SDK before the token matched; a request head is read within
  HEAD_TIMEOUT_S and HEAD_LIMIT bytes, or refused (a silent or endless client holds no more
  than its own socket).
- Every refusal is counted by reason (`refused`) and logged in one line (the first
  LOGGED_REFUSALS, then counted only), never raised; a failed TLS handshake is one too.
- It runs its own asyncio loop in one thread; `stop()` closes the listener and every spliced
  connection and joins the thread. Counts are read after `stop()` (or racily, as figures).
"""

from __future__ import annotations

import asyncio
import hmac
import logging
import ssl
import threading
from collections.abc import Awaitable, Callable
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

from dqpid.errors import LiveViewError

log = logging.getLogger("dqpid.services.live.gate")

HEAD_TIMEOUT_S = 10.0  # a client must send its upgrade request within this
HEAD_LIMIT = 16384  # bytes of request line and headers (browsers send ~1 KiB)
LOGGED_REFUSALS = 20  # refusals logged one line each; later ones are only counted
TOKEN_PARAM = "token"
SUBPROTOCOL = "foxglove.sdk.v1"  # the only one the SDK's server speaks
_CHUNK = 65536


def check_request(head: bytes, token: str) -> tuple[str | None, bytes]:
    """(None, the head without its token) if the request line carries `token` and the
    request offers SUBPROTOCOL, else (the refusal's reason, b""): bad_request, no_token,
    wrong_token or wrong_subprotocol (the SDK would refuse that handshake after admission)."""
    line, sep, rest = head.partition(b"\r\n")
    parts = line.split(b" ")
    if not sep or len(parts) != 3 or parts[0] != b"GET" or not parts[2].startswith(b"HTTP/"):
        return "bad_request", b""
    try:
        target = parts[1].decode("ascii")
        url = urlsplit(target)
        query = parse_qsl(url.query, keep_blank_values=True)
    except (UnicodeDecodeError, ValueError):
        return "bad_request", b""
    given = [v for k, v in query if k == TOKEN_PARAM]
    if not given:
        return "no_token", b""
    # compare_digest on bytes: constant time in the token's content, whatever its length.
    if len(given) != 1 or not hmac.compare_digest(given[0].encode(), token.encode()):
        return "wrong_token", b""
    if SUBPROTOCOL not in _offered_subprotocols(rest):
        return "wrong_subprotocol", b""
    kept = urlencode([(k, v) for k, v in query if k != TOKEN_PARAM])
    clean = urlunsplit(("", "", url.path or "/", kept, url.fragment)).encode("ascii")
    return None, b" ".join((parts[0], clean, parts[2])) + sep + rest


def _offered_subprotocols(headers: bytes) -> set[str]:
    """The WebSocket subprotocols a request's headers offer."""
    offered: set[str] = set()
    for line in headers.split(b"\r\n"):
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == b"sec-websocket-protocol":
            offered |= {p.strip() for p in value.decode("latin-1").split(",")}
    return offered


def refusal_response(reason: str) -> bytes:
    if reason == "wrong_subprotocol":
        text = (f"this live view speaks the {SUBPROTOCOL} WebSocket subprotocol only (current "
                "Foxglove); the client offered another")
    else:
        text = f"this live view needs the run's token, ws://HOST:PORT/?{TOKEN_PARAM}=TOKEN"
    body = f"refused ({reason}): {text}\n".encode()
    status = "401 Unauthorized" if reason in ("no_token", "wrong_token") else "400 Bad Request"
    return (f"HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {len(body)}\r\n"
            f"Connection: close\r\n\r\n").encode() + body


class TokenGate:
    """Listens on host:port from `start()` to `stop()`, forwarding admitted clients to
    127.0.0.1:upstream_port (see the module docstring)."""

    def __init__(self, host: str, port: int, upstream_port: int, token: str,
                 tls: ssl.SSLContext | None = None) -> None:
        if not token:
            raise LiveViewError("the live view's token is empty")
        self.host, self.port, self.upstream_port = host, port, upstream_port
        self.tls = tls
        self._token = token
        self.admitted = 0
        self.refused: dict[str, int] = {}  # by reason
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, name="live-gate", daemon=True)
        self._server: asyncio.Server | None = None
        self._started = threading.Event()
        self._counted = threading.Condition()  # notified at each refusal
        self._error: BaseException | None = None

    def start(self) -> None:
        """Bound and listening on return; LiveViewError (one line) if the address is taken."""
        self._thread.start()
        self._started.wait()
        if self._error is not None:
            self._thread.join()
            raise LiveViewError(f"cannot serve the live view on {self.host}:{self.port}: "
                                f"{self._error}")

    def stop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join()

    def _run(self) -> None:
        loop = self._loop
        asyncio.set_event_loop(loop)
        loop.set_exception_handler(self._on_loop_error)
        try:
            self._server = loop.run_until_complete(asyncio.start_server(
                self._guarded(self._serve), self.host, self.port, limit=HEAD_LIMIT))
        except OSError as exc:
            self._error = exc
            self._started.set()
            loop.close()
            return
        self.port = self._server.sockets[0].getsockname()[1]
        self._started.set()
        try:
            loop.run_forever()
        finally:
            self._server.close()
            tasks = asyncio.all_tasks(loop)  # every connection's, started or not yet
            for task in tasks:
                task.cancel()
            loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
            loop.run_until_complete(self._server.wait_closed())
            loop.close()

    def _guarded(self, serve: Callable[[asyncio.StreamReader, asyncio.StreamWriter],
                                       Awaitable[None]]
                 ) -> Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]]:
        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            try:
                await serve(reader, writer)
            except (OSError, asyncio.IncompleteReadError):
                pass  # a peer that went away mid-way: its connection ends, nothing else
            except asyncio.CancelledError:
                pass  # stop(): ended as a finished task (asyncio reports a cancelled one)
            finally:
                writer.close()
        return handle

    def wait_refused(self, count: int, timeout_s: float) -> bool:
        """Whether `count` refusals were counted within `timeout_s` (a refusal the peer
        sees only as a closed connection, such as a failed TLS handshake, is counted after it)."""
        with self._counted:
            return self._counted.wait_for(lambda: sum(self.refused.values()) >= count,
                                          timeout_s)

    def _refuse(self, reason: str, peer: object, why: object = None) -> None:
        with self._counted:
            self.refused[reason] = self.refused.get(reason, 0) + 1
            self._counted.notify_all()
        total = sum(self.refused.values())
        if total <= LOGGED_REFUSALS:
            log.warning("refused a live viewer from %s: %s%s%s", peer, reason,
                        "" if why is None else f" ({why})",
                        "" if total < LOGGED_REFUSALS else " (further refusals only counted)")

    def _on_loop_error(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        # asyncio's default prints a traceback; one line is enough for what a peer caused.
        log.warning("live view gate: %s (%s)", context.get("message", "error"),
                    context.get("exception"))

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        if self.tls is not None:  # here, not in start_server, so a failed handshake is counted
            try:
                await writer.start_tls(self.tls, ssl_handshake_timeout=HEAD_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:  # ssl.SSLError is an OSError
                self._refuse("tls_handshake", peer, exc)
                return
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
        except (TimeoutError, asyncio.LimitOverrunError, asyncio.IncompleteReadError):
            self._refuse("incomplete_request", peer)
            return
        reason, forwarded = check_request(head, self._token)
        if reason is not None:
            self._refuse(reason, peer)
            writer.write(refusal_response(reason))
            await writer.drain()
            return
        self.admitted += 1
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port)
        try:
            up_writer.write(forwarded)
            await asyncio.gather(_pipe(reader, up_writer), _pipe(up_reader, writer))
        finally:
            up_writer.close()


async def _pipe(source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
    """Copy until `source` ends, then end `sink`'s sending side (or close it)."""
    try:
        while data := await source.read(_CHUNK):
            sink.write(data)
            await sink.drain()
    finally:
        if sink.can_write_eof():
            try:
                sink.write_eof()
            except OSError:
                sink.close()
        else:
            sink.close()
