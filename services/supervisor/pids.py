"""`<out>/pids.json`: which processes a run consists of, kept current while it runs.

Written atomically (temporary file + rename) at start-up, after every restart and at the end,
so a reader never sees a half-written file. It tells a user (or a test) which pid to signal to
stop or kill one service, and where the run's bus is:

    {"run_id": "...", "hub": "tcp/127.0.0.1:P", "supervisor_pid": N, "state": "running",
     "services": {"agent0": {"kind": "agent", "pid": N, "pids": [N, ...], "restarts": 0,
                             "listen": "tcp/127.0.0.1:P", "exit_codes": [...], "log": "..."}}}

`pids` lists every process started for a service, oldest first (the last one is `pid`);
`state` is "starting", "running", then (every process stopped) "finished" (the run completed),
"failed" or "stopped" (by a signal); on a full disk too (see `write_pids`).
"""

from __future__ import annotations

import json
import logging
import os
import socket
from pathlib import Path
from typing import Any

from dqpid.errors import output_error
from dqpid.services.supervisor.process import Child

log = logging.getLogger("dqpid.supervisor")
PIDS_FILE = "pids.json"


def pids_record(run_id: str, hub: str, children: list[Child], state: str) -> dict[str, Any]:
    return {
        "run_id": run_id,
        "hub": hub,
        "supervisor_pid": os.getpid(),
        "host": socket.gethostname(),  # with the pid: whether the run is still going
        "state": state,
        "services": {
            c.spec.id: {
                "kind": c.spec.name,
                "pid": c.pid,
                "pids": list(c.pids),
                "restarts": c.restarts,
                "listen": c.spec.listen,
                "exit_codes": list(c.exit_codes),
                "log": str(c.log_path),
            }
            for c in children
        },
    }


def write_pids(out_dir: Path, record: dict[str, Any]) -> Path:
    """Write the record atomically; on a full disk in place (truncating the old file frees
    the blocks the new text needs), so the final state is still written; OutputError if
    that fails too. No temporary file is left either way."""
    path = out_dir / PIDS_FILE
    tmp = path.with_suffix(".json.tmp")
    text = json.dumps(record, indent=2) + "\n"
    try:
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        log.warning("%s: cannot write it atomically (%s): rewriting it in place", path,
                    exc.strerror or exc)
        try:
            with open(path, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError:
            raise output_error(path, exc) from None
    return path
