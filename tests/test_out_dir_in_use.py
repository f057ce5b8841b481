"""A run folder whose run is still going is refused, in one line, before any work; a stale
pids.json (a dead or foreign process, another host, a final state) never blocks a new run."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dqpid.cli import main
from dqpid.cli_common import check_out_dir, run_still_going
from dqpid.errors import ConfigError

READY = "import sys; print('up', flush=True); sys.stdin.read()"


def _started(cmd: list[str]) -> subprocess.Popen[bytes]:
    """`cmd` once it runs (its /proc cmdline is its own only after exec)."""
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert proc.stdout is not None and proc.stdout.readline() == b"up\n"
    return proc


@pytest.fixture
def supervisor_like() -> Iterator[subprocess.Popen[bytes]]:
    """A live process whose command line names dqpid, as a supervisor's does."""
    proc = _started([sys.executable, "-c", READY, "dqpid", "run"])
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait()


def _pids(out: Path, pid: int, state: str = "running", host: str | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    record = {"run_id": "husky-1-2", "supervisor_pid": pid, "state": state,
              "host": host or socket.gethostname(), "services": {}}
    (out / "pids.json").write_text(json.dumps(record))


def test_a_folder_with_a_run_going_is_refused(
    tmp_path: Path, supervisor_like: subprocess.Popen[bytes]
) -> None:
    _pids(tmp_path, supervisor_like.pid)
    with pytest.raises(ConfigError, match=r"the run husky-1-2 is still going there "
                                          rf"\(supervisor pid {supervisor_like.pid}\)"):
        check_out_dir(tmp_path)


def test_dqpid_run_says_it_in_one_line_and_moves_nothing(
    tmp_path: Path, supervisor_like: subprocess.Popen[bytes], capsys: pytest.CaptureFixture[str]
) -> None:
    _pids(tmp_path, supervisor_like.pid)
    assert main(["run", "scenarios/husky.toml", "--steps", "2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "still going there" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pids.json"]  # nothing set aside


@pytest.mark.parametrize("case", ["finished", "other host", "not dqpid", "gone"])
def test_a_stale_record_never_blocks(
    tmp_path: Path, supervisor_like: subprocess.Popen[bytes], case: str
) -> None:
    pid = supervisor_like.pid
    if case == "not dqpid":
        other = _started([sys.executable, "-c", READY])
        pid = other.pid
    if case == "gone":
        supervisor_like.kill()
        supervisor_like.wait()
    _pids(tmp_path, pid, state="finished" if case == "finished" else "running",
          host="elsewhere" if case == "other host" else None)
    try:
        assert run_still_going(tmp_path) == ""
        check_out_dir(tmp_path)  # no error
    finally:
        if case == "not dqpid":
            other.kill()
            other.wait()
