"""Learners on other machines: test hosts made of network namespaces, a real split run.

Host A (198.18.1.1) runs `dqpid service router` and `dqpid run` with `[services]
remote_agents = true` (logger, replay and plants; no agent); the agents run on hosts B and C
and reach the run only through the router over the veth links. In lockstep the run must be
bit-identical to the one-process run: the recorded GainCommands of every step and the summary
metrics equal `dqpid sim`'s, whether the agent is a Zenoh client or a peer, with or without
usrpwd authentication and access control at the router, and with two agents on two hosts
sharing the one replay service on host A.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dqpid.bus.run_credentials import load_credentials
from dqpid.inprocess import run_inprocess
from dqpid.schemas.messages import GainCommand, ReplayStats
from dqpid.schemas.scenario import load_scenario
from tests.network.netns import HostNet
from tests.network.remote_run import (
    ROUTER_PORT,
    Site,
    as_array,
    recorded_gains,
    reference_gains,
    wait_for_line,
    write_scenario,
)
from tests.tls_certs import TestCA

pytestmark = [pytest.mark.integration, pytest.mark.netns, pytest.mark.timeout(150)]

SERVICES_USER, SERVICES_PW = "dqpid-services", "svc-secret"
AGENT_USER, AGENT_PW = "learner0", "l0-secret"
SUPERVISOR_USER, SUPERVISOR_PW = "run-boss", "boss-secret"


def secured_router_args(tmp: Path) -> list[str]:
    creds = tmp / "credentials.txt"
    creds.write_text(f"{SERVICES_USER}:{SERVICES_PW}\n{AGENT_USER}:{AGENT_PW}\n"
                     f"{SUPERVISOR_USER}:{SUPERVISOR_PW}\n")
    return ["--credentials-file", str(creds), "--agent-user", f"{AGENT_USER}=agent0",
            "--service-user", SERVICES_USER, "--supervisor-user", SUPERVISOR_USER]


def mutual_tls(tmp: Path, router_ip: str) -> tuple[list[str], list[str], dict[str, str]]:
    """(router args, agent args, host A's environment) for mutual TLS, from a fresh CA."""
    ca = TestCA(tmp / "pki")
    server, services, learner = (ca.issue("router", (router_ip,)),
                                 ca.issue("services", ("dqpid-services",)),
                                 ca.issue("learner", ("learner0",)))
    router = ["--tls-ca", str(ca.cert), "--tls-cert", str(server.cert), "--tls-key",
              str(server.key), "--tls-mutual"]
    agent = ["--tls-ca", str(ca.cert), "--tls-cert", str(learner.cert), "--tls-key",
             str(learner.key), "--tls-mutual"]
    env = {"DQPID_TLS_CA": str(ca.cert), "DQPID_TLS_CERT": str(services.cert),
           "DQPID_TLS_KEY": str(services.key), "DQPID_TLS_MUTUAL": "1"}
    return router, agent, env


@pytest.mark.parametrize("security", ["open", "usrpwd+acl", "mutual-tls"])
def test_remote_agent_run_equals_one_process(net: HostNet, tmp_path: Path,
                                             security: str) -> None:
    a = net.add_host("a")
    net.add_host("b")
    tls = security == "mutual-tls"
    site = Site(net, tmp_path / "scenario.toml", "net1", tmp_path, scheme="tls" if tls else "tcp")
    scenario_path = write_scenario(site.scenario, site.router_endpoint, run_id="net1", steps=30)
    router_args, agent_args, env = [], [], {}
    if security == "usrpwd+acl":
        router_args = secured_router_args(tmp_path)
        agent_args = ["--user", AGENT_USER, "--password", AGENT_PW]
        # Host A's own sessions (logger, replay, plant) authenticate too, and check each
        # other: usrpwd is all-or-nothing per link. Only the supervisor's user may start and
        # stop the run.
        env = {"DQPID_ZENOH_USER": SERVICES_USER, "DQPID_ZENOH_PASSWORD": SERVICES_PW,
               "DQPID_ZENOH_CREDENTIALS_FILE": str(tmp_path / "credentials.txt"),
               "DQPID_SUPERVISOR_USER": SUPERVISOR_USER,
               "DQPID_SUPERVISOR_PASSWORD": SUPERVISOR_PW}
    elif tls:  # every link to the router encrypted, and each side shows a certificate
        router_args, agent_args, env = mutual_tls(tmp_path, a.addr)
    wait_for_line(site.router(*router_args), "routing on")
    # The agent starts first, on its own host, and is ready (without a replay service to wait
    # for) before the supervisor exists: it repeats "ready" until the supervisor sees it.
    agent = site.agent("b", 0, "--announce-s", "1", "--replay-wait-s", "0.5", *agent_args)
    wait_for_line(agent, "controls plant0")
    site.supervisor(env=env or None)
    site.wait_supervisor(120)
    assert agent.wait(20) == 0, agent.log()

    scenario = load_scenario(scenario_path)
    np.testing.assert_array_equal(as_array(recorded_gains(site.recording(), "agent0")),
                                  as_array(reference_gains(scenario, 0)))
    local = run_inprocess(scenario).summary
    summary = site.summary()
    assert summary["metrics_raw"] == local["metrics_raw"]
    assert summary["agent"]["final_gains"] == local["agent"]["final_gains"]
    assert summary["failed"] is None
    assert all(s["exit_code"] == 0 for s in summary["services"].values()), summary["services"]
    rx, tx = net.link_bytes("b")
    print(f"FIGURES remote-agent {security}: host B link rx {rx} B, tx {tx} B, "
          f"run wall {summary.get('wall_time_s')} s, startup {summary.get('startup_s')} s")


def test_a_default_run_secures_its_remote_learner_with_one_copied_file(
    net: HostNet, tmp_path: Path,
) -> None:
    """No router of ours, no credential or certificate made by hand: `dqpid run` is the hub on
    `services.router`, over TLS with a CA it made, and the learner joins with the run's
    credentials.json (host B reads the run folder as a copy would be read). A session from host
    B without the file reaches nothing: plain TCP finds no listener, TLS without credentials
    is refused."""
    a = net.add_host("a")
    net.add_host("b")
    site = Site(net, tmp_path / "scenario.toml", "net5", tmp_path)
    write_scenario(site.scenario, site.router_endpoint, run_id="net5", steps=30)
    site.supervisor(insecure=False)
    creds = site.out / "credentials.json"
    deadline = time.monotonic() + 30
    while not creds.exists():  # written before any service starts
        assert site.procs["supervisor"].alive() and time.monotonic() < deadline
        time.sleep(0.05)
    hub = load_credentials(creds).hub
    assert hub == f"tls/{a.addr}:{ROUTER_PORT}"
    assert (creds.stat().st_mode & 0o777) == 0o600
    base = [sys.executable, "-m", "dqpid.services.agent", "--run", "net5", "--index", "0",
            "--scenario", str(site.scenario), "--mode", "client", "--replay-wait-s", "0.5"]
    intruders = [site._spawn("b", "intruder-tcp", [*base, "--connect", site.router_endpoint]),
                 site._spawn("b", "intruder-tls", [*base, "--connect", hub, "--tls-ca",
                                                   str(site.out / "tls" / "ca.pem")])]
    for intruder in intruders:
        assert intruder.wait(30) != 0, intruder.log()  # no session: nothing reached the run
    own = site.out / "credentials-agent0.json"  # agent0's role only: the file to copy
    assert set(load_credentials(own).roles) == {"agent0"}
    agent = site.agent("b", 0, "--announce-s", "1", "--replay-wait-s", "5", "--credentials",
                       str(own), connect=False)
    site.wait_supervisor(120)
    assert agent.wait(20) == 0, agent.log()
    scenario = load_scenario(site.scenario)
    np.testing.assert_array_equal(as_array(recorded_gains(site.recording(), "agent0")),
                                  as_array(reference_gains(scenario, 0)))
    summary = site.summary()
    assert summary["secured"] is True and summary["failed"] is None
    rx, tx = net.link_bytes("b")
    print(f"FIGURES remote-agent default (usrpwd + rules + TLS): host B link rx {rx} B, "
          f"tx {tx} B, run wall {summary.get('wall_time_s')} s")


def test_two_remote_agents_share_one_replay(net: HostNet, tmp_path: Path) -> None:
    a = net.add_host("a")
    net.add_host("b")
    net.add_host("c")
    scenario_path = write_scenario(tmp_path / "scenario.toml", a.endpoint(ROUTER_PORT),
                                   run_id="net2", steps=25, plants=2)
    site = Site(net, scenario_path, "net2", tmp_path)
    wait_for_line(site.router(), "routing on")
    site.supervisor()
    # agent0 is a peer (it also listens on host B), agent1 a client of the router.
    agents = [site.agent("b", 0, "--announce-s", "1", "--replay-wait-s", "30", mode="peer"),
              site.agent("c", 1, "--announce-s", "1", "--replay-wait-s", "30")]
    site.wait_supervisor(120)
    for agent in agents:
        assert agent.wait(20) == 0, agent.log()

    scenario = load_scenario(scenario_path)
    rec = site.recording()
    for i in (0, 1):  # each learner's own-scope minibatches came from the shared service
        np.testing.assert_array_equal(as_array(recorded_gains(rec, f"agent{i}")),
                                      as_array(reference_gains(scenario, i)))
    stats = rec.of_type(ReplayStats)[-1]
    assert set(stats.per_source) == {"agent0", "agent1"}
    assert stats.served > 0
    print(f"FIGURES two-agents: replay stored per source {stats.per_source}, served "
          f"{stats.served}")


def _routed_site(net: HostNet, tmp_path: Path, run_id: str, steps: int,
                 every: int = 50) -> Site:
    """Hosts A (router, supervisor) and B, the scenario written, the router routing."""
    a = net.add_host("a")
    net.add_host("b")
    site = Site(net, tmp_path / "scenario.toml", run_id, tmp_path)
    write_scenario(site.scenario, a.endpoint(ROUTER_PORT), run_id=run_id, steps=steps,
                   every=every)
    wait_for_line(site.router(), "routing on")
    return site


def test_a_remote_agent_with_another_scenario_fails_the_start_naming_it(
    net: HostNet, tmp_path: Path
) -> None:
    site = _routed_site(net, tmp_path, "net3", steps=30)
    # Host B's copy was edited (or host A's run given --steps): 31 steps instead of 30.
    elsewhere = Site(net, tmp_path / "b" / "scenario.toml", "net3", tmp_path / "b")
    elsewhere.scenario.parent.mkdir()
    write_scenario(elsewhere.scenario, site.router_endpoint, run_id="net3", steps=31)
    agent = elsewhere.agent("b", 0, "--announce-s", "1", "--replay-wait-s", "0.5")
    site.supervisor()
    code = site.procs["supervisor"].wait(90)
    out = site.procs["supervisor"].log()
    assert code == 1, out
    assert ("agent/agent0 runs another scenario than this run's "
            f"({site.out / 'scenario.toml'})") in out
    assert agent.wait(20) is not None  # the run's stop reached it, and says why there too
    assert "supervisor's stop: agent/agent0 runs another scenario" in agent.log()


def test_a_remote_agent_that_leaves_is_reported_and_rejoins_with_resume(
    net: HostNet, tmp_path: Path
) -> None:
    site = _routed_site(net, tmp_path, "net4", steps=600, every=20)
    ckpt = tmp_path / "agent-checkpoints"
    args = ("--announce-s", "1", "--replay-wait-s", "0.5", "--checkpoint-dir", str(ckpt))
    first = site.agent("b", 0, *args)
    site.supervisor()
    deadline = time.monotonic() + 60
    while not any(ckpt.glob("agent0-*.npz")) and time.monotonic() < deadline:
        time.sleep(0.02)
    first.signal(signal.SIGKILL)
    assert first.wait(10) is not None
    log = site.procs["supervisor"].log
    deadline = time.monotonic() + 20
    while "left the run" not in log() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "agent/agent0 (started elsewhere) left the run: its liveliness token is gone" in log()
    second = site.agent("b", 0, *args, "--resume")  # the same command plus --resume
    site.wait_supervisor(120)
    assert second.wait(20) == 0, second.log()
    assert "agent/agent0 is back after" in log()
    assert "resumed from" in second.log()
    steps = {m.step for m in site.recording().of_type(GainCommand) if m.agent_id == "agent0"}
    assert steps == set(range(load_scenario(site.scenario).steps))
    svc = site.summary()["services"]["agent0"]  # started elsewhere, reported all the same
    assert (svc["remote"], svc["exit_code"], svc["restarts"]) == (True, 0, 1)
    (resumed,) = svc["resumed_at"]  # a checkpoint step (every 20), taken before the kill
    assert resumed >= 20 and resumed % 20 == 0
    assert "agent0 (remote) exit 0 restarts 1" in log()
    back = log().split("agent/agent0 is back after ", 1)[1].split(" s", 1)[0]
    resumed = second.log().split("resumed from ", 1)[1].split("\n", 1)[0]
    print(f"FIGURES remote-agent rejoin: back after {back} s; resumed from {resumed}")
