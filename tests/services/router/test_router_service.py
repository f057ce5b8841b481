"""`dqpid service router`: a Zenoh router process that two client sessions talk through.

Also checks the `dqpid service NAME ARGS...` forwarding: the router is started through the
`dqpid` command line, and `--help` lists the services and each service's own options.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import pytest
import zenoh

from dqpid import topics
from dqpid.bus import Publisher, Subscription, free_tcp_port, loopback, open_session, zenoh_config
from dqpid.cli import main as cli_main
from dqpid.errors import BusError
from dqpid.schemas.messages import GainCommand

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
RUN = "routed"


@contextmanager
def client(endpoint: str, timeout_s: float = 20.0) -> Iterator[zenoh.Session]:
    """A client session of the router (retried until the router listens)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with open_session(zenoh_config("client", connect=[endpoint])) as session:
                yield session
                return
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_clients_talk_through_the_router_started_by_the_cli() -> None:
    endpoint = loopback(free_tcp_port())
    proc = subprocess.Popen([sys.executable, "-m", "dqpid", "service", "router", "--run", RUN,
                             "--listen", endpoint], stderr=subprocess.PIPE)
    try:
        with ExitStack() as stack:
            a, b = stack.enter_context(client(endpoint)), stack.enter_context(client(endpoint))
            sub = stack.enter_context(Subscription(b, topics.agent_gains(RUN, "agent0"),
                                                   GainCommand))
            pub = stack.enter_context(Publisher(a, topics.agent_gains(RUN, "agent0")))
            assert pub.wait_matched(15.0)
            cmd = GainCommand(agent_id="agent0", plant_id="plant0", step=3, gains=(1.0, 2.0),
                              t_ns=7)
            pub.put(cmd)
            assert sub.inbox.get(timeout=15.0).message == cmd
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_service_help_lists_the_services_and_forwards_help(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as top:
        cli_main(["service", "--help"])
    assert top.value.code == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in ("plant", "agent", "replay", "logger", "router"))
    with pytest.raises(SystemExit) as plant:
        cli_main(["service", "plant", "--help"])
    assert plant.value.code == 0
    options = capsys.readouterr().out
    assert "--agent-id" in options and "--command-timeout-steps" in options
    with pytest.raises(SystemExit) as router:
        cli_main(["service", "router"])  # no --listen: a usage error, not a traceback
    assert router.value.code == 2
    assert "--listen" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "named"), [
    (["plant"], "--scenario"),
    (["agent"], "--scenario"),
    (["plant", "--scenario", "scenarios/husky.toml", "--command-timeout-steps", "0"],
     "--command-timeout-steps"),
    (["agent", "--scenario", "scenarios/husky.toml", "--index", "-1"], "--index"),
    (["agent", "--scenario", "scenarios/husky.toml", "--gap-steps", "0"], "--gap-steps"),
    (["agent", "--scenario", "scenarios/husky.toml", "--replay-wait-s", "-1"], "--replay-wait-s"),
])
def test_a_bad_or_missing_service_flag_is_a_usage_error_naming_it(
    argv: list[str], named: str, capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exc:  # exits before any session opens
        cli_main(["service", *argv])
    assert exc.value.code == 2
    assert named in capsys.readouterr().err


def test_the_router_logs_who_joins_and_leaves_and_names_another_run() -> None:
    from dqpid.bus import declare_alive

    endpoint = loopback(free_tcp_port())
    proc = subprocess.Popen(
        [sys.executable, "-m", "dqpid", "service", "router", "--run", RUN, "--listen", endpoint],
        stderr=subprocess.PIPE, text=True)
    try:
        with client(endpoint) as a:
            with declare_alive(a, RUN, "agent", "agent0"), \
                    declare_alive(a, "lab-2", "agent", "agent1"):
                time.sleep(1.0)  # the router polls its liveliness view every 0.2 s
            time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        err = proc.stderr.read() if proc.stderr else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert f"agent/agent0 of run {RUN} joined\n" in err
    assert f"agent/agent1 of run lab-2 joined (this router was started with --run {RUN})" in err
    assert f"agent/agent0 of run {RUN} left" in err and "agent/agent1 of run lab-2 left" in err
