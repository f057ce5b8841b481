"""`<out>/pids.json`: which processes a run consists of, kept current while it runs.

Written atomically (temporary file + rename) at start-up, after every restart and at the end,
so a reader never sees a half-written file. It tells a user (or a test) which pid to signal to
stop or kill one service, and where the run's bus is:

    {"run_id": "...", "hub": "tcp/127.0.0.1:P", "supervisor_pid": N, "state": "running",
     "services": {"agent0": {"kind": "agent", "pid": N, "pids": [N, ...], "restarts": 0,
                             "listen": "tcp/127.0.0.1:P", "exit_codes": [...], "log": "..."}}}

`pids` lists every process started for a service, oldest first (the last one is `pid`);
`state` is "starting", "running", then (every process stopped) "finished" (the run completed),
"failed" or "stopped" (by a signal).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from dqpid.services.supervisor.process import Child

PIDS_FILE = "pids.json"


def pids_record(run_id: str, hub: str, children: list[Child], state: str) -> dict[str, Any]:
    return {
        "run_id": run_id,
        "hub": hub,
        "supervisor_pid": os.getpid(),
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
    path = out_dir / PIDS_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)
    return path
