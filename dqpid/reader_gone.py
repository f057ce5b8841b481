"""Standard output that outlives its reader, for the commands that write a run's files.

`dqpid run ... | head -1` closes the pipe after one line. The run itself is fine: it should
go on, write summary.json and the recording, and exit as it would have; only what it prints
has nowhere to go. Without this, the next progress line raises BrokenPipeError in the middle
of the run and the run is lost.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections.abc import Iterator
from typing import TextIO


class ReaderMayLeave(io.TextIOBase):
    """Writes to `stream` until its reader has gone, then drops what is written (and points
    the descriptor at /dev/null, so the interpreter's last flush at exit does not fail)."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.gone = False

    def write(self, text: str) -> int:
        if not self.gone:
            try:
                self._stream.write(text)
            except BrokenPipeError:
                self._left()
        return len(text)

    def flush(self) -> None:
        if not self.gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._left()

    def isatty(self) -> bool:
        return self._stream.isatty()

    def fileno(self) -> int:
        return self._stream.fileno()

    def _left(self) -> None:
        self.gone = True
        to_devnull(self._stream)


def to_devnull(stream: TextIO) -> None:
    """Point `stream`'s descriptor at /dev/null, so that what is still buffered, flushed at
    exit, raises no second BrokenPipeError (nothing for a stream without a descriptor)."""
    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())


@contextlib.contextmanager
def reader_may_leave() -> Iterator[ReaderMayLeave]:
    """sys.stdout, for the duration, a `ReaderMayLeave` around the real one."""
    safe = ReaderMayLeave(sys.stdout)
    with contextlib.redirect_stdout(safe):
        yield safe
