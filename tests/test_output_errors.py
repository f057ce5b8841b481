"""A disk that refuses a write (full, read-only) is one line and exit 1, and leaves no temporary
file: the write layer with ENOSPC injected (real disks: tests/integration/test_disk.py)."""

from __future__ import annotations

import errno
import json
from pathlib import Path
from typing import Any

import pytest

from dqpid.cli import main
from dqpid.cli_common import check_out_dir, write_json
from dqpid.errors import OutputError
from dqpid.services.supervisor.pids import PIDS_FILE, write_pids

REAL_WRITE_TEXT = Path.write_text


def full_disk_for_new_files(monkeypatch: pytest.MonkeyPatch) -> None:
    """Path.write_text fails with ENOSPC (after creating the empty file, as a full disk does)."""
    def write_text(self: Path, data: str, *args: Any, **kwargs: Any) -> int:
        REAL_WRITE_TEXT(self, "", *args, **kwargs)
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(Path, "write_text", write_text)


def test_pids_json_reaches_its_final_state_on_a_full_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_pids(tmp_path, {"state": "running"})
    full_disk_for_new_files(monkeypatch)
    write_pids(tmp_path, {"state": "failed"})  # in place: the old file's room takes it
    assert json.loads((tmp_path / PIDS_FILE).read_text())["state"] == "failed"
    assert sorted(p.name for p in tmp_path.iterdir()) == [PIDS_FILE]  # no pids.json.tmp


def test_pids_json_that_cannot_be_written_at_all_is_an_output_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    full_disk_for_new_files(monkeypatch)

    def no_room(*args: Any, **kwargs: Any) -> Any:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("builtins.open", no_room)
    with pytest.raises(OutputError, match=r"pids\.json: cannot write: No space left on device"):
        write_pids(tmp_path, {"state": "failed"})
    assert list(tmp_path.iterdir()) == []


def test_a_json_file_on_a_full_disk_is_an_output_error_without_a_temporary_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    full_disk_for_new_files(monkeypatch)
    with pytest.raises(OutputError, match=r"summary\.json: cannot write: No space left"):
        write_json(tmp_path / "summary.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_a_read_only_out_folder_is_exit_1_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def read_only(*args: Any, **kwargs: Any) -> Any:
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr("tempfile.TemporaryFile", read_only)
    with pytest.raises(OutputError, match="cannot write there: Read-only file system"):
        check_out_dir(tmp_path / "out")
    assert main(["sim", "scenarios/husky.toml", "--steps", "2", "--out",
                 str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err == f"dqpid: --out {tmp_path / 'out'}: cannot write there: Read-only file system\n"
