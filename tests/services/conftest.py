"""Fixtures of the service tests (the classes behind them are in service_harness.py)."""

from __future__ import annotations

import itertools
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from dqpid import topics
from dqpid.bus import Subscription, free_tcp_port, loopback, open_session, zenoh_config
from dqpid.schemas.messages import Lifecycle
from tests.services.service_harness import Hub, Lifecycles, ServiceProcess, Spawn, start_service

_RUNS = itertools.count()


@pytest.fixture
def hub() -> Iterator[Hub]:
    """The test's listening peer session and a run id of its own."""
    endpoint = loopback(free_tcp_port())
    with open_session(zenoh_config(listen=[endpoint])) as session:
        yield Hub(session, endpoint, f"t{os.getpid()}-{next(_RUNS)}")


@pytest.fixture
def lifecycles(hub: Hub) -> Iterator[Lifecycles]:
    with Subscription(hub.session, topics.lifecycle_all(hub.run), Lifecycle) as sub:
        yield Lifecycles(sub)


@pytest.fixture
def spawn(hub: Hub, tmp_path: Path) -> Iterator[Spawn]:
    """`spawn(name, *args)` starts a service process; all are killed by pid at the end."""
    started: list[ServiceProcess] = []

    def start(name: str, *args: str) -> ServiceProcess:
        proc = start_service(hub, name, args, tmp_path / f"{name}-{len(started)}.stderr")
        started.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in started:
            proc.signal(signal.SIGKILL)
            proc.popen.wait(timeout=10)
