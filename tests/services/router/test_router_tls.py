"""TLS links: a router listening on a `tls/` endpoint, clients that verify it (and, with mutual
TLS, that it verifies), certificates from a CA made inside the test."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
import zenoh

from dqpid import topics
from dqpid.bus import (
    Publisher,
    Subscription,
    TlsFiles,
    free_tcp_port,
    open_session,
    zenoh_config,
)
from dqpid.errors import BusError
from dqpid.schemas.messages import GainCommand
from tests.tls_certs import TestCA

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]
RUN = "tls-run"
CMD = GainCommand(agent_id="agent0", plant_id="plant0", step=1, gains=(1.0, 2.0), t_ns=3)


@contextmanager
def router(tmp_path: Path, endpoint: str, *args: str) -> Iterator[subprocess.Popen[bytes]]:
    log = tmp_path / "router.log"
    with open(log, "wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", "dqpid", "service", "router", "--run",
                                 RUN, "--listen", endpoint, *args], stderr=err)
    try:
        deadline = time.monotonic() + 30
        while "routing on" not in log.read_text(errors="replace"):
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        yield proc
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


@contextmanager
def client(endpoint: str, tls: TlsFiles) -> Iterator[zenoh.Session]:
    with open_session(zenoh_config("client", connect=[endpoint], tls=tls)) as session:
        yield session


def exchange(a: zenoh.Session, b: zenoh.Session) -> GainCommand:
    with Subscription(b, topics.agent_gains(RUN, "agent0"), GainCommand) as sub, \
            Publisher(a, topics.agent_gains(RUN, "agent0")) as pub:
        assert pub.wait_matched(15.0)
        pub.put(CMD)
        message: GainCommand = sub.inbox.get(timeout=15.0).message
        return message


@pytest.fixture
def ca(tmp_path: Path) -> TestCA:
    return TestCA(tmp_path / "pki")


def test_clients_talk_over_tls_and_a_client_trusting_another_ca_is_refused(
    tmp_path: Path, ca: TestCA
) -> None:
    server = ca.issue("router")
    endpoint = f"tls/localhost:{free_tcp_port()}"
    with router(tmp_path, endpoint, "--tls-cert", str(server.cert), "--tls-key",
                str(server.key)):
        trusting = TlsFiles(ca=str(ca.cert))
        with ExitStack() as stack:
            a = stack.enter_context(client(endpoint, trusting))
            b = stack.enter_context(client(endpoint, trusting))
            assert exchange(a, b) == CMD
        stranger = TestCA(tmp_path / "other-pki", "another CA")
        with pytest.raises(BusError), client(endpoint, TlsFiles(ca=str(stranger.cert))):
            pass
        # Plain TCP to a TLS listener does not get a session either.
        with pytest.raises(BusError), client(endpoint.replace("tls/", "tcp/"), TlsFiles()):
            pass


def test_mutual_tls_refuses_a_client_without_a_certificate_of_the_ca(
    tmp_path: Path, ca: TestCA
) -> None:
    server, learner = ca.issue("router"), ca.issue("learner", ("learner0",))
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    with router(tmp_path, endpoint, "--tls-ca", str(ca.cert), "--tls-cert", str(server.cert),
                "--tls-key", str(server.key), "--tls-mutual"):
        with pytest.raises(BusError), client(endpoint, TlsFiles(ca=str(ca.cert))):
            pass
        stranger = TestCA(tmp_path / "other-pki", "another CA").issue("intruder")
        with pytest.raises(BusError), client(endpoint, TlsFiles(
                ca=str(ca.cert), cert=str(stranger.cert), key=str(stranger.key), mutual=True)):
            pass
        mine = TlsFiles(ca=str(ca.cert), cert=str(learner.cert), key=str(learner.key),
                        mutual=True)
        with client(endpoint, mine) as a, client(endpoint, mine) as b:
            assert exchange(a, b) == CMD


def test_a_tls_listener_without_a_certificate_is_a_usage_error(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "dqpid", "service", "router", "--run", RUN,
                           "--listen", f"tls/localhost:{free_tcp_port()}"],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert "a tls/ listener needs a certificate" in proc.stderr
    assert "Traceback" not in proc.stderr
