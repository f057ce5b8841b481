"""Standard output whose reader has gone: writes are dropped, the process goes on."""

from __future__ import annotations

import io
import os

from dqpid.reader_gone import ReaderMayLeave


def test_after_the_reader_closes_writes_are_dropped_without_an_error() -> None:
    read_fd, write_fd = os.pipe()
    stream = io.TextIOWrapper(os.fdopen(write_fd, "wb"), encoding="utf-8")
    safe = ReaderMayLeave(stream)
    safe.write("first line\n")
    safe.flush()
    assert os.read(read_fd, 100) == b"first line\n"
    os.close(read_fd)  # `| head -1` has what it wanted
    assert safe.write("a progress line\n" * 1000) == 16 * 1000
    safe.flush()
    assert safe.gone
    safe.write("the summary\n")  # dropped: no BrokenPipeError, now or at the last flush
    safe.flush()
    stream.close()  # the descriptor points at /dev/null: the buffered rest goes there
