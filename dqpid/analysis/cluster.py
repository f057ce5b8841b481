"""A sweep's runs as tasks on a Dask cluster (`dqpid compare --dask ADDRESS`).

What runs where, retries and work stealing are the scheduler's: this module only connects
(or starts a LocalCluster for "local"), maps the job function over the jobs' plain arguments
and gathers the results in job order. The function goes by reference (its module and name,
as Dask pickles functions), the arguments are strings and the results bytes: every worker
needs the same DQPID installed, and nothing else of ours crosses the network.

dask.distributed is imported only here, so the rest of the library works without it (the
`cluster` extra; `make` installs it).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Sequence
from typing import Any

from dqpid.errors import ConfigError

log = logging.getLogger("dqpid.compare")
LOCAL = "local"  # --dask local: a LocalCluster on this machine
CONNECT_TIMEOUT_S = 30.0


def _client(address: str, workers: int | None, stack: contextlib.ExitStack) -> Any:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError("--dask needs dask.distributed: pip install 'dqpid[cluster]'") from None
    if address == LOCAL:
        # One thread per worker process: a run holds the GIL the whole time.
        cluster = stack.enter_context(LocalCluster(
            n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
            dashboard_address=None))
        return stack.enter_context(Client(cluster))
    try:
        return stack.enter_context(Client(address, timeout=CONNECT_TIMEOUT_S))
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--dask {address}: cannot reach the Dask scheduler there "
                          f"({type(exc).__name__}: {exc})") from None


def run_on_dask(address: str, job: Callable[[str, str | None], bytes], tomls: Sequence[str],
                baselines: Sequence[str | None], workers: int | None = None) -> list[bytes]:
    """`job(toml, baseline)` for every pair, as tasks of the scheduler at `address` ("local":
    a LocalCluster of `workers` processes); the results in the order of the pairs."""
    with contextlib.ExitStack() as stack:
        client = _client(address, workers, stack)
        # pure=False: every run is its own task, even where two jobs are alike.
        futures = client.map(job, list(tomls), list(baselines), pure=False)
        results: list[bytes] = client.gather(futures)
        ran_on = {w for ws in client.who_has(futures).values() for w in ws}
        print(f"  {len(futures)} runs on {len(ran_on)} Dask workers "
              f"({client.scheduler.address})", flush=True)
        return results
