"""`dqpid compare --dask` across test hosts: a scheduler on host A, a worker on each of hosts B
and C (network namespaces on one virtual switch), the sweep started on host A.

The runs cross the veth links as tasks (plain arguments out, summary bytes back) and the
figures in compare.json are the local sweep's.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.analysis.dask_sweep import (
    RUNS,
    assert_same_figures,
    compare_args,
    local_compare,
    read_compare,
)
from tests.network.netns import HostNet

pytest.importorskip("distributed")
pytestmark = [pytest.mark.integration, pytest.mark.netns, pytest.mark.timeout(240)]
DASK = str(Path(sys.executable).with_name("dask"))
PORT = 8786
WAIT_FOR_WORKERS = ("import sys; from distributed import Client; "
                    "c = Client(sys.argv[1], timeout=60); c.wait_for_workers(2, timeout=60); "
                    "c.close()")


def test_a_sweep_across_hosts_gives_the_local_figures(net: HostNet, tmp_path: Path) -> None:
    a, b, c = (net.add_host(name) for name in "abc")
    address = f"tcp://{a.addr}:{PORT}"
    logs = tmp_path / "logs"
    net.spawn("a", "scheduler", [DASK, "scheduler", "--host", a.addr, "--port", str(PORT),
                                 "--no-dashboard"], logs)
    for host in (b, c):
        net.spawn(host.name, f"worker-{host.name}",
                  [DASK, "worker", address, "--host", host.addr, "--nthreads", "1",
                   "--no-dashboard", "--local-directory", str(tmp_path / host.name)], logs)
    joined = net.spawn("a", "wait", [sys.executable, "-c", WAIT_FOR_WORKERS, address], logs)
    assert joined.wait(90) == 0, joined.log()
    sweep = net.spawn("a", "compare", [sys.executable, "-m", "dqpid",
                                       *compare_args(tmp_path / "dask", "--dask", address)],
                      logs)
    assert sweep.wait(180) == 0, sweep.log()
    assert f"{RUNS} runs on 2 Dask workers ({address})" in sweep.log()
    assert_same_figures(read_compare(tmp_path / "dask"), local_compare(tmp_path / "local"))
