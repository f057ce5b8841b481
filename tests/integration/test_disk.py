"""`dqpid run` on a disk that fills up, or is read-only: one line, exit 1, pids.json final.

The disks are small tmpfs file systems mounted under the test's tmp_path (root needed, as for
tests/network; without it the tests skip, which CI counts as a failure).
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.integration.run_harness import scenario_variant, start_run

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]
Mount = Callable[..., Path]


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Mount]:
    mounted: list[Path] = []

    def mount(size: str, *options: str) -> Path:
        where = tmp_path / f"disk{len(mounted)}"
        where.mkdir()
        opts = ",".join((f"size={size}", *options))
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        mounted.append(where)
        return where

    try:
        yield mount
    finally:
        for where in mounted:
            subprocess.run(["umount", "-l", str(where)], check=False)


def test_a_disk_that_fills_up_fails_the_run_in_one_line(
    small_disk: Mount, tmp_path: Path
) -> None:
    disk = small_disk("300k")  # the recording outgrows it near step 100
    run = start_run(scenario_variant("husky", tmp_path / "husky.toml", steps=400), disk,
                    "--quiet")
    try:
        assert run.wait(120) == 1
    finally:
        run.kill_everything()
    err = run.stderr()
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("dqpid run: FAILED: ") and "No space left on device" in last
    pids = (disk / "pids.json").read_text()
    assert '"state": "failed"' in pids  # the final state, written in place on the full disk
    leftovers = [p.name for p in disk.iterdir() if p.name.endswith((".tmp", ".recovering"))]
    assert leftovers == []
    print(f"FIGURES full disk: {last}")


def test_a_read_only_out_folder_is_one_line_and_exit_1(
    small_disk: Mount, tmp_path: Path
) -> None:
    disk = small_disk("1m", "ro")
    cmd = [sys.executable, "-m", "dqpid", "run", "scenarios/husky.toml", "--steps", "2",
           "--out", str(disk / "run")]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).parents[2],
                         check=False, timeout=60)
    assert out.returncode == 1
    assert out.stderr == f"dqpid: --out {disk / 'run'}: cannot write there: Read-only file " \
                         "system\n"
