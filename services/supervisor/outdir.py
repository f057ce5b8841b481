"""A run's output folder: what a run leaves there, and moving an earlier run's files aside.

A new run never mixes with an earlier one in the same folder: before it starts, everything an
earlier run left (RUN_FILES, the recording's part files and the torn originals `dqpid recover`
kept of them) moves to `DIR/previous-<wall ns>/`, together, so that folder is one whole
earlier run. Without this a restarted agent would resume from the earlier run's newest
checkpoint, and logs would be appended to. Anything else in DIR stays put.
"""

from __future__ import annotations

import logging
import re
import time
from pathlib import Path

from dqpid.recording import RECORDING_FILE

log = logging.getLogger("dqpid.supervisor")

RUN_FILES = frozenset({RECORDING_FILE, "summary.json", "scenario.toml", "pids.json", "replay",
                       "checkpoints", "logs", "report", "credentials.json", "zenoh-users.txt",
                       "tls", "trace.npz"})  # trace.npz: what `dqpid sim` writes
# The recording's parts, the torn originals `dqpid recover` kept of them, role credentials.
_PART = re.compile(r"run(\.part\d+)?\.mcap\.torn\d*|run\.part\d+\.mcap"
                   r"|credentials-[A-Za-z0-9_.-]+\.json")


def set_aside_earlier(out_dir: Path) -> Path | None:
    """Move an earlier run's files in `out_dir` to a new `previous-<ns>/`; that folder or None."""
    if not out_dir.is_dir():
        return None
    earlier = sorted(p for p in out_dir.iterdir()
                     if p.name in RUN_FILES or _PART.fullmatch(p.name))
    if not earlier:
        return None
    aside = out_dir / f"previous-{time.time_ns()}"
    aside.mkdir()
    for p in earlier:
        p.rename(aside / p.name)
    log.info("moved an earlier run's %s to %s", ", ".join(p.name for p in earlier), aside)
    return aside
