"""The shared service runtime: finding the supervisor, noticing it is gone, heartbeats."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from dqpid.schemas.messages import Heartbeat
from dqpid.services import context
from dqpid.services.context import HEARTBEAT_S, ServiceContext
from dqpid.services.shutdown import (
    SUPERVISOR_PID_ENV,
    supervisor_gone,
    supervisor_pid,
    watch_supervisor,
)

pytestmark = pytest.mark.timeout(30)


@pytest.mark.parametrize(("value", "expected"), [
    ("4242", 4242), ("", None), ("1", None), ("0", None), ("-5", None), ("12ab", None),
])
def test_supervisor_pid_reads_only_a_plausible_pid(
    monkeypatch: pytest.MonkeyPatch, value: str, expected: int | None
) -> None:
    monkeypatch.setenv(SUPERVISOR_PID_ENV, value)
    assert supervisor_pid() == expected


def test_without_the_variable_there_is_no_supervisor(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(SUPERVISOR_PID_ENV, raising=False)
    assert supervisor_pid() is None


def test_a_live_parent_is_not_gone_an_exited_process_is() -> None:
    assert not supervisor_gone(os.getpid(), os.getppid())
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True, timeout=20)
    assert supervisor_gone(int(done.stdout), os.getppid())  # reaped: no such process
    assert supervisor_gone(os.getpid(), os.getppid() + 1)  # re-parented


def test_the_watch_sets_stop_when_the_supervisor_exits() -> None:
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        stop = threading.Event()
        thread = watch_supervisor(stop, child.pid)
        assert not stop.wait(1.2)  # alive: the watch keeps quiet
        child.kill()
        child.wait(timeout=10)
        assert stop.wait(5)
        thread.join(timeout=5)
        assert not thread.is_alive()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=10)


GRANDCHILD = """
import signal, sys, time
from dqpid.services.shutdown import die_with_parent
def on_term(signum, frame):
    print("sigterm", flush=True)
    sys.exit(0)
signal.signal(signal.SIGTERM, on_term)
print("asked" if die_with_parent(signal.SIGTERM) else "refused", flush=True)
time.sleep(30)
"""
PARENT = """
import subprocess, sys
child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], stdout=sys.stdout)
print(child.pid, flush=True)
sys.stdin.readline()  # exits when the test closes stdin, leaving the child behind
"""


def test_die_with_parent_sends_sigterm_when_the_parent_exits() -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT, GRANDCHILD], text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert parent.stdout is not None and parent.stdin is not None
    child = int(parent.stdout.readline())
    try:
        assert parent.stdout.readline().strip() == "asked"
        parent.stdin.close()  # the parent exits; the kernel signals the child
        assert parent.wait(timeout=10) == 0
        assert parent.stdout.readline().strip() == "sigterm"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
            parent.wait(timeout=10)


def test_the_stop_handler_never_waits_for_a_lock_its_own_thread_holds() -> None:
    from dqpid.services.shutdown import install_stop_handlers

    signals = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
    before = {sig: signal.getsignal(sig) for sig in signals}
    stop = threading.Event()
    try:
        install_stop_handlers(stop)
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        with stop._cond:  # as if the signal landed inside stop.set() on this thread
            handler(signal.SIGTERM, None)
            handler(signal.SIGTERM, None)  # and a second one right after
        assert stop.wait(5)
        handler(signal.SIGTERM, None)  # once stopped, a repeat does nothing
    finally:
        for sig, h in before.items():
            signal.signal(sig, h)


def test_a_child_gets_the_supervisors_pid_but_not_its_credentials(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dqpid.services.supervisor.credentials import SUPERVISOR_PASSWORD_ENV, SUPERVISOR_USER_ENV
    from dqpid.services.supervisor.process import child_env

    monkeypatch.setenv(SUPERVISOR_USER_ENV, "run-boss")
    monkeypatch.setenv(SUPERVISOR_PASSWORD_ENV, "boss-secret")
    monkeypatch.setenv("DQPID_ZENOH_USER", "dqpid-services")
    env = child_env()
    assert env[SUPERVISOR_PID_ENV] == str(os.getpid())
    assert env["DQPID_ZENOH_USER"] == "dqpid-services"
    assert SUPERVISOR_USER_ENV not in env and SUPERVISOR_PASSWORD_ENV not in env


def test_the_supervisors_own_user_needs_its_password(monkeypatch: pytest.MonkeyPatch) -> None:
    from dqpid.errors import ConfigError
    from dqpid.services.supervisor.credentials import (
        SUPERVISOR_PASSWORD_ENV,
        SUPERVISOR_USER_ENV,
        supervisor_credentials,
    )

    monkeypatch.setenv("DQPID_ZENOH_USER", "svc")
    monkeypatch.setenv("DQPID_ZENOH_PASSWORD", "svc-pw")
    monkeypatch.delenv(SUPERVISOR_USER_ENV, raising=False)
    assert supervisor_credentials() == ("svc", "svc-pw")
    monkeypatch.setenv(SUPERVISOR_USER_ENV, "run-boss")
    monkeypatch.delenv(SUPERVISOR_PASSWORD_ENV, raising=False)
    with pytest.raises(ConfigError, match=SUPERVISOR_PASSWORD_ENV):
        supervisor_credentials()
    monkeypatch.setenv(SUPERVISOR_PASSWORD_ENV, "boss-pw")
    assert supervisor_credentials() == ("run-boss", "boss-pw")


class _Sent:
    def __init__(self) -> None:
        self.messages: list[Heartbeat] = []

    def put(self, msg: Heartbeat) -> None:
        self.messages.append(msg)


def test_beat_publishes_at_most_once_per_period_with_increasing_seq(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    now = [100.0]
    monkeypatch.setattr(context.time, "monotonic", lambda: now[0])
    sent = _Sent()
    ctx = ServiceContext("replay", argparse.Namespace(run="r1", id="replay0"), None,  # type: ignore[arg-type]
                         threading.Event(), None, _heartbeat=sent)  # type: ignore[arg-type]
    for _ in range(50):  # a busy loop: one beat, not fifty
        ctx.beat()
    now[0] += HEARTBEAT_S * 0.9
    ctx.beat()
    now[0] += HEARTBEAT_S * 0.2
    ctx.beat()
    assert [(m.service, m.id, m.seq) for m in sent.messages] == [("replay", "replay0", 1),
                                                                 ("replay", "replay0", 2)]
    assert all(m.wall_t_ns > 0 and m.pid == os.getpid() for m in sent.messages)


def test_ready_carries_the_scenario_digest_and_the_version_and_other_states_neither() -> None:
    from dqpid import __version__
    from dqpid.schemas.scenario import load_scenario, scenario_digest

    scenario = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "husky.toml")
    sent = _Sent()
    ctx = ServiceContext("agent", argparse.Namespace(run="r1", id="agent0"), None,  # type: ignore[arg-type]
                         threading.Event(), scenario, _lifecycle=sent)  # type: ignore[arg-type]
    ctx.lifecycle("starting")
    ctx.lifecycle("ready", "fresh")
    starting, ready = sent.messages
    assert (starting.scenario_sha256, starting.version) == ("", "")  # type: ignore[attr-defined]
    assert ready.scenario_sha256 == scenario_digest(scenario)  # type: ignore[attr-defined]
    assert ready.version == __version__  # type: ignore[attr-defined]
