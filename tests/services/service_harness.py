"""The service tests' harness: a hub session, service processes, a Lifecycle log.

The fixtures in tests/services/conftest.py build on these classes.

- `Hub`: the test's own peer session listening on a free 127.0.0.1 port (what the supervisor's
  session is in a run) and the run id.
- `start_service`: `python -m dqpid.services.<name>` listening on its own free port and
  connected to the hub, stderr to a file; the `spawn` fixture kills what it started by pid.
- `Lifecycles`: every Lifecycle of the run, subscribed before any process starts, so a test
  waits for a service's "ready" without missing it.
Multicast scouting is off (bus.zenoh_config), so parallel runs never meet.
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import zenoh

from dqpid.bus import Subscription, free_tcp_port, loopback, zenoh_config
from dqpid.schemas.messages import Lifecycle


@dataclass
class Hub:
    session: zenoh.Session
    endpoint: str
    run: str


def peer_config(hub: Hub) -> zenoh.Config:
    """Config of another peer session of the test (an agent), connected to the hub."""
    return zenoh_config(listen=[loopback(free_tcp_port())], connect=[hub.endpoint])


@dataclass
class ServiceProcess:
    name: str
    popen: subprocess.Popen[bytes]
    stderr_path: Path

    @property
    def pid(self) -> int:
        return self.popen.pid

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def signal(self, sig: signal.Signals) -> None:
        if self.popen.poll() is None:
            os.kill(self.pid, sig)

    def wait(self, timeout_s: float) -> int:
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} (pid {self.pid}) still running after {timeout_s} s; "
                        f"stderr:\n{self.stderr()}")


Spawn = Callable[..., ServiceProcess]  # the `spawn` fixture: spawn(name, *args)


def start_service(hub: Hub, name: str, args: tuple[str, ...], stderr_path: Path,
                  ) -> ServiceProcess:
    cmd = [sys.executable, "-m", f"dqpid.services.{name}", "--run", hub.run,
           "--listen", loopback(free_tcp_port()), "--connect", hub.endpoint, *args]
    with open(stderr_path, "wb") as err:
        popen = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
    return ServiceProcess(name, popen, stderr_path)


@dataclass
class Lifecycles:
    sub: Subscription[Lifecycle]
    seen: list[Lifecycle] = field(default_factory=list)

    def wait_for(self, service: str, state: str, timeout_s: float = 20.0,
                 proc: ServiceProcess | None = None) -> Lifecycle:
        """The first Lifecycle of `service` in `state` (fails early if `proc` exits first)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for lc in self.seen:
                if lc.service == service and lc.state == state:
                    return lc
            if proc is not None and proc.popen.poll() is not None:
                pytest.fail(f"{service} exited with {proc.popen.returncode} before {state!r}; "
                            f"stderr:\n{proc.stderr()}")
            left = deadline - time.monotonic()
            if left <= 0:
                pytest.fail(f"no {service} {state!r} within {timeout_s} s; seen {self.seen}")
            with contextlib.suppress(queue.Empty):
                self.seen.append(self.sub.inbox.get(timeout=min(left, 0.1)).message)

    def clear(self) -> None:
        self.seen.clear()
