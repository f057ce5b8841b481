"""The floor of the round-trip bench: a raw TCP echo between two processes on one machine.

One connection on 127.0.0.1 with TCP_NODELAY. Each request is a length-prefixed frame (4 bytes
big-endian, then the payload); the answer is one frame holding the encoded StepResult the Zenoh
echo sends, prepared once, so neither side decodes or encodes anything: what remains is the
kernel's loopback path and one Python read/write per direction.

Run: `python -m dqpid.bench.tcp_echo`; it prints its port on the first stdout line and
exits when the client closes the connection.
"""

from __future__ import annotations

import socket
import struct
import sys
from collections.abc import Sequence

from dqpid.bench.samples import step_result
from dqpid.schemas.messages import encode_message

HEADER = struct.Struct(">I")


def recv_exact(sock: socket.socket, n: int, buf: bytearray) -> bool:
    """Fill buf[:n] from the socket; False on EOF."""
    view, got = memoryview(buf), 0
    while got < n:
        k = sock.recv_into(view[got:n])
        if k == 0:
            return False
        got += k
    return True


def frame(payload: bytes) -> bytes:
    return HEADER.pack(len(payload)) + payload


def serve(conn: socket.socket, reply: bytes) -> int:
    """Answer frames until EOF; the number answered."""
    buf = bytearray(1 << 16)
    answered = 0
    while recv_exact(conn, HEADER.size, buf):
        (n,) = HEADER.unpack_from(buf)
        if n > len(buf):
            buf = bytearray(n)
        if not recv_exact(conn, n, buf):
            break
        conn.sendall(reply)
        answered += 1
    return answered


def main(argv: Sequence[str] | None = None) -> int:
    del argv  # no options
    reply = frame(encode_message(step_result(1)))
    with socket.create_server(("127.0.0.1", 0)) as server:
        print(server.getsockname()[1], flush=True)
        conn, _ = server.accept()
        with conn:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            serve(conn, reply)
    return 0


if __name__ == "__main__":
    sys.exit(main())
