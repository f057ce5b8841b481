"""`dqpid run --prepare` / `--external` and services started with `--standalone`.

The integration test starts the very commands of the compose profile (services/supervisor/
compose.py) as processes on 127.0.0.1, each endpoint moved to a free loopback port. The
supervisor starts only after a probe session has seen every service report "ready", so it can
learn that only from their repeated announcements (without them even the probe, connected
through the router before the services started, misses the logger's and the replay's first
report); then every process must end by itself and the run must equal `dqpid sim`. A service
stopped with SIGSTOP (a hung loop) must fail the run with a line saying it hung.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from dqpid import topics
from dqpid.bus import Delivery, Subscription, free_tcp_port, loopback, open_session
from dqpid.inprocess import run_inprocess
from dqpid.schemas.messages import AgentStatus, Lifecycle
from dqpid.schemas.scenario import Scenario, load_scenario, scenario_to_toml, with_overrides
from dqpid.services.supervisor.compose import profile_services, retarget
from dqpid.services.supervisor.compose_secrets import write_profile_secrets
from dqpid.services.supervisor.external import _distinct, reported_exit
from dqpid.services.supervisor.prepare import prepare, write_scenario
from tests.integration.run_harness import probe_config

REPO = Path(__file__).resolve().parents[3]


def _husky(steps: int = 400) -> Scenario:
    return with_overrides(load_scenario(REPO / "scenarios" / "husky.toml"), steps=steps)


def test_prepare_moves_an_earlier_runs_files_aside(tmp_path: Path) -> None:
    for name in ("run.mcap", "run.part1.mcap", "run.mcap.torn", "run.part1.mcap.torn2",
                 "summary.json", "scenario.toml", "notes.txt"):
        (tmp_path / name).write_text(name)
    for folder in ("replay", "checkpoints", "previous-1"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "f").write_text(folder)
    path = prepare(_husky(), tmp_path)
    assert path == tmp_path / "scenario.toml"
    assert path.read_text() == scenario_to_toml(_husky())
    aside = [p for p in tmp_path.iterdir()
             if p.name.startswith("previous-") and p.name != "previous-1"]
    assert len(aside) == 1
    assert sorted(p.name for p in aside[0].iterdir()) == [
        "checkpoints", "replay", "run.mcap", "run.mcap.torn", "run.part1.mcap",
        "run.part1.mcap.torn2", "scenario.toml", "summary.json"]
    assert (aside[0] / "replay" / "f").read_text() == "replay"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["notes.txt", "previous-1", aside[0].name, "scenario.toml"])


def test_prepare_in_a_fresh_folder_only_writes_the_scenario(tmp_path: Path) -> None:
    prepare(_husky(20), tmp_path / "new")
    assert [p.name for p in (tmp_path / "new").iterdir()] == ["scenario.toml"]


def test_write_scenario_leaves_an_identical_file_alone(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, _husky())
    before = os.stat(path)
    write_scenario(tmp_path, _husky())
    after = os.stat(path)
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)
    write_scenario(tmp_path, _husky(20))
    assert load_scenario(path).steps == 20


@pytest.mark.parametrize(("detail", "code"), [
    ('{"exit_code": 0, "rejected": {}}', 0), ('{"exit_code": 3}', 3), ("{not json", None),
    ("", None), ('{"exit_code": "0"}', None), ("[1]", None)])
def test_reported_exit(detail: str, code: int | None) -> None:
    assert reported_exit(detail) == code


def test_repeated_ready_reports_count_once() -> None:
    assert _distinct(["a", "a", "a", "b", "b", "a"]) == ["a", "b", "a"]
    assert _distinct([]) == []


# --- a whole run of standalone services ---------------------------------------------------


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen[bytes]]]:
    started: list[subprocess.Popen[bytes]] = []
    yield started
    for p in started:  # whatever the test did, nothing outlives it
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def _start(cmd: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", "dqpid", *cmd], stdout=out,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def _wait_ready(inbox: queue.Queue[Delivery[Lifecycle]], keys: set[str], logs: Path) -> None:
    """Until every "<service>/<id>" in `keys` has reported "ready" once."""
    ready: set[str] = set()
    deadline = time.monotonic() + 60
    while not keys <= ready:
        if time.monotonic() > deadline:
            pytest.fail(f"not ready: {sorted(keys - ready)}; logs in {logs}")
        with contextlib.suppress(queue.Empty):
            ev = inbox.get(timeout=0.1).message
            if ev.state == "ready":
                ready.add(f"{ev.service}/{ev.id}")


def _launch(tmp_path: Path, processes: list[subprocess.Popen[bytes]],
            scenario: Scenario) -> tuple[list[str], Path, str]:
    """Start the profile's services, wait until each is ready, then start its supervisor.

    The profile's secrets are made as `dqpid compose-secrets` makes them, in one folder that
    stands for every container's /run/secrets. The service names in `processes` order, the
    folder of their logs, the router's endpoint.
    """
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "husky.toml").write_text(scenario_to_toml(scenario))
    write_profile_secrets(tmp_path / "secrets", "husky", scenario)
    services = profile_services("husky", scenario, runs=tmp_path / "runs",
                                scenarios=tmp_path / "scenarios", secrets=tmp_path / "secrets")
    router = loopback(free_tcp_port())
    logs = tmp_path / "logs"
    logs.mkdir()
    prepare_cmd = services.pop("husky-prepare")["command"]
    prep = subprocess.run([sys.executable, "-m", "dqpid", *prepare_cmd], capture_output=True,
                          text=True, timeout=60, check=False)
    assert prep.returncode == 0, prep.stderr
    cmds = {name: retarget(body["command"], loopback(free_tcp_port()), router)
            for name, body in services.items()}
    cmds["husky-router"][cmds["husky-router"].index("--listen") + 1] = router
    # The run is secured: every session is a client of the router, which must be up first
    # (it says so in its log); the probe logs in as the run's observer.
    processes.append(_start(cmds["husky-router"], logs / "husky-router.log"))
    deadline = time.monotonic() + 30
    while "routing on" not in (logs / "husky-router.log").read_text():
        assert processes[-1].poll() is None and time.monotonic() < deadline, \
            (logs / "husky-router.log").read_text()
        time.sleep(0.05)
    probe_cfg = probe_config(tmp_path / "secrets", router)
    with open_session(probe_cfg) as probe, \
            Subscription(probe, topics.lifecycle_all("husky"), Lifecycle) as lifecycle:
        for name, cmd in cmds.items():
            if name not in ("husky-supervisor", "husky-router"):
                processes.append(_start(cmd, logs / f"{name}.log"))
        _wait_ready(lifecycle.inbox, {"logger/logger0", "replay/replay0", "plant/plant0",
                                      "agent/agent0"}, logs)
    processes.append(_start(cmds["husky-supervisor"], logs / "husky-supervisor.log"))
    return list(services), logs, router


@pytest.mark.integration
def test_an_external_run_of_standalone_services_ends_by_itself_and_equals_sim(
    tmp_path: Path, processes: list[subprocess.Popen[bytes]],
) -> None:
    scenario = _husky(12)
    services, logs, _ = _launch(tmp_path, processes, scenario)
    codes = {}
    for name, p in zip(services, processes, strict=True):
        try:
            codes[name] = p.wait(timeout=90)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{name} did not end by itself:\n{(logs / f'{name}.log').read_text()}")
    everything = "\n".join(f"--- {n}\n{(logs / f'{n}.log').read_text()}" for n in services)
    assert codes == dict.fromkeys(services, 0), everything
    out = tmp_path / "runs" / "husky"
    assert not list(out.glob("credentials*")) and not (out / "tls").exists()  # secrets only
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed"] is None and summary["recording"]["complete"] is True
    assert summary["services"]["replay0"]["starts"] == ["recovered 0 transitions"]
    reference = run_inprocess(scenario).summary
    assert summary["metrics"] == json.loads(json.dumps(reference["metrics"]))


@pytest.mark.integration
def test_a_hung_external_service_fails_the_run_saying_so(
    tmp_path: Path, processes: list[subprocess.Popen[bytes]],
) -> None:
    scenario = with_overrides(_husky(20_000), services={"hang_timeout_s": 5.0})
    services, logs, router = _launch(tmp_path, processes, scenario)
    replay = processes[services.index("husky-replay0")]
    supervisor = processes[services.index("husky-supervisor")]
    with open_session(probe_config(tmp_path / "secrets", router)) as probe, \
            Subscription(probe, topics.agent_status_all("husky"), AgentStatus) as status:
        deadline = time.monotonic() + 60
        while True:  # the run has started ...
            with contextlib.suppress(queue.Empty):
                if status.inbox.get(timeout=0.1).message.step >= 20:
                    break
            if time.monotonic() > deadline or supervisor.poll() is not None:
                pytest.fail(f"no step 20:\n{(logs / 'husky-supervisor.log').read_text()}")
    time.sleep(1.5)  # ... and the supervisor has heard the replay beat
    os.kill(replay.pid, signal.SIGSTOP)
    try:
        code = supervisor.wait(timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the supervisor ran on:\n{(logs / 'husky-supervisor.log').read_text()}")
    last = (logs / "husky-supervisor.log").read_text().strip().splitlines()[-1]
    assert code == 1, last
    assert "replay/replay0 hung: no heartbeat for" in last
    summary = json.loads((tmp_path / "runs" / "husky" / "summary.json").read_text())
    assert summary["services"]["replay0"]["hung"] == 1 and summary["failed"] in last
    assert summary["services"]["agent0"]["hung"] == 0  # slowed by the replay, not silent
