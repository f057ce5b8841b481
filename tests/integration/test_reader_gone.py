"""`dqpid run ... | head -1` and `dqpid sim ... | head -1`: the run goes on to its end.

Proves: once the reader of stdout has gone (it closed the pipe after the first line), the
command still completes the run, writes summary.json, exits 0 and prints no traceback; before,
the next progress line raised BrokenPipeError mid-run and no summary was written.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.integration.run_harness import REPO, SCENARIOS

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


@pytest.mark.parametrize("command", ["run", "sim"])
def test_a_run_whose_reader_left_still_ends_with_its_summary(tmp_path: Path, command: str) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dqpid", command, str(SCENARIOS / "husky.toml"), "--steps", "40",
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, cwd=REPO)
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    assert first.startswith(f"dqpid {command} ".encode())
    proc.stdout.close()  # as `head -1` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=150) == 0, err
    assert "Traceback" not in err and "Broken pipe" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["metrics"]["iae"]["v_x"] > 0
