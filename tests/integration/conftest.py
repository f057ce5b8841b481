"""Fixtures of the integration tests (real `dqpid run` processes on 127.0.0.1).

`launch(scenario, *args, name=...)` starts `dqpid run` with --out under the test's tmp_path;
at the end of the test every process of every launched run is SIGKILLed by pid (the supervisor
and each child pids.json ever listed), whatever the test did.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.integration.run_harness import DqpidRun, start_run

Launch = Callable[..., DqpidRun]


@pytest.fixture
def launch(tmp_path: Path) -> Iterator[Launch]:
    runs: list[DqpidRun] = []

    def start(scenario: Path, *args: str, name: str = "run") -> DqpidRun:
        run = start_run(scenario, tmp_path / name, *args)
        runs.append(run)
        return run

    try:
        yield start
    finally:
        for run in runs:
            run.kill_everything()
        left = [(run.out.name, run.live_pids()) for run in runs if run.live_pids()]
        assert not left, f"processes still alive after SIGKILL: {left}"
