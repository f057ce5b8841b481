"""`dqpid compare --dask`: the sweep's runs as tasks on a Dask cluster give the local figures.

A scheduler and two workers run as separate processes on loopback (the `dask scheduler` and
`dask worker` commands a user runs); `--dask local` starts a LocalCluster. In both cases
compare.json equals the local sweep's, run for run (each run's wall time aside), and the
runs ran on both workers.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dqpid.bus import free_tcp_port
from dqpid.cli import main as dqpid_main
from tests.analysis.dask_sweep import (
    RUNS,
    assert_same_figures,
    compare_args,
    local_compare,
    read_compare,
)

distributed = pytest.importorskip("distributed")
pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]
DASK = str(Path(sys.executable).with_name("dask"))


def start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


@pytest.fixture
def scheduler(tmp_path: Path) -> Iterator[str]:
    """The address of a scheduler with two single-thread workers, all three processes."""
    assert shutil.which(DASK), DASK
    address = f"tcp://127.0.0.1:{free_tcp_port()}"
    port = address.rsplit(":", 1)[1]
    procs = [start([DASK, "scheduler", "--host", "127.0.0.1", "--port", port,
                    "--no-dashboard"], tmp_path / "scheduler.log")]
    procs += [start([DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                     "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}")],
                    tmp_path / f"worker{i}.log") for i in (1, 2)]
    try:
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)  # both have joined the scheduler
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def test_a_sweep_on_two_workers_gives_the_local_figures(
        scheduler: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    want = local_compare(tmp_path / "local")
    assert dqpid_main(compare_args(tmp_path / "dask", "--dask", scheduler)) == 0
    assert f"{RUNS} runs on 2 Dask workers ({scheduler})" in capsys.readouterr().out
    assert_same_figures(read_compare(tmp_path / "dask"), want)


def test_a_local_cluster_gives_the_local_figures(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    want = local_compare(tmp_path / "local")
    assert dqpid_main(compare_args(tmp_path / "dask", "--dask", "local", "--workers", "2")) == 0
    assert f"{RUNS} runs on 2 Dask workers" in capsys.readouterr().out
    assert_same_figures(read_compare(tmp_path / "dask"), want)


def test_an_unreachable_scheduler_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr("dqpid.analysis.cluster.CONNECT_TIMEOUT_S", 1.0)
    address = f"tcp://127.0.0.1:{free_tcp_port()}"
    assert dqpid_main(compare_args(tmp_path / "x", "--dask", address)) == 2  # a usage error
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"dqpid: --dask {address}: cannot reach the Dask "
                                               "scheduler there"), err
