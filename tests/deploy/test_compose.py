"""The shipped Dockerfile and docker-compose.yml, for real: a short Husky run under compose.

One module fixture does the slow part once: a private dockerd, a base image from Debian
packages (debootstrap, cached as a tarball between runs), the project image built from a host
wheelhouse with `--network none`, then `docker compose --profile husky up` on the shipped
compose file with a 20-step husky.toml mounted as the scenarios folder (DQPID_SCENARIOS) and the
compose network put inside 198.19.0.0/16. The run folder is copied out of the `runs` volume,
everything is taken down and dockerd is stopped before the tests look at the copy.

Needs root and dockerd, docker, debootstrap (.ci/run installs docker.io, docker-compose and
debootstrap). From nothing it takes minutes (debootstrap, vfs layers); the cached tarball saves
the debootstrap part.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from dqpid.analysis.recording import RunRecording, read_run
from dqpid.inprocess import run_inprocess
from dqpid.schemas.messages import AgentStatus, GainCommand, PlantState, StepResult
from dqpid.schemas.scenario import Scenario, load_scenario, scenario_to_toml, with_overrides
from tests.deploy.docker_harness import (
    REPO,
    SUBNET,
    base_tarball,
    build_context,
    compose_command,
    dockerd,
)

pytestmark = [pytest.mark.integration, pytest.mark.docker, pytest.mark.slow,
              pytest.mark.timeout(3600)]

PROFILE = "husky"
PROJECT = "dqpidtest"
TAG = "dqpid-test:compose"
STEPS = 20
CONTAINERS = {"prepare", "router", "logger0", "replay0", "plant0", "agent0", "supervisor"}


@dataclass(frozen=True)
class ComposeRun:
    up: subprocess.CompletedProcess[str]
    exit_codes: dict[str, int]  # service name without the profile prefix -> exit code
    out: Path  # a copy of /runs/husky from the volume
    scenario: Scenario


def _needs() -> str | None:
    if os.geteuid() != 0:
        return "needs root (dockerd, debootstrap)"
    missing = [t for t in ("dockerd", "docker", "debootstrap") if shutil.which(t) is None]
    if shutil.which("docker-compose") is None:
        missing.append("docker-compose")
    return f"missing {', '.join(missing)} (apt-get install docker.io docker-compose " \
           "debootstrap)" if missing else None


def _override(path: Path) -> Path:
    path.write_text(f"networks:\n  dqpid:\n    ipam:\n      config:\n"
                    f"        - subnet: {SUBNET}\n")
    return path


def _exit_codes(docker: Callable[..., str]) -> dict[str, int]:
    out = docker("ps", "-a", "--filter", f"label=com.docker.compose.project={PROJECT}",
                 "--format", '{{.Label "com.docker.compose.service"}} {{.ID}}')
    codes = {}
    for line in out.split("\n"):
        if line.strip():
            service, cid = line.split()
            codes[service.removeprefix(f"{PROFILE}-")] = int(
                docker("inspect", "-f", "{{.State.ExitCode}}", cid).strip())
    return codes


@pytest.fixture(scope="module")
def compose_run(tmp_path_factory: pytest.TempPathFactory) -> ComposeRun:
    why = _needs()
    if why:
        pytest.skip(why)
    work = tmp_path_factory.mktemp("docker")
    scenario = with_overrides(load_scenario(REPO / "scenarios" / f"{PROFILE}.toml"), steps=STEPS)
    scenarios = work / "scenarios"
    scenarios.mkdir()
    (scenarios / f"{PROFILE}.toml").write_text(scenario_to_toml(scenario))
    with dockerd() as d:
        base = d.import_base(base_tarball(work))
        context = work / "context"
        context.mkdir()
        d.build(build_context(context), TAG, base)
        compose = [*compose_command(d.env), "-f", str(REPO / "docker-compose.yml"),
                   "-f", str(_override(work / "override.yml")), "-p", PROJECT,
                   "--profile", PROFILE]
        pull = ["--pull", "never"] if compose[:2] == ["docker", "compose"] else []
        env = {**d.env, "DQPID_IMAGE": TAG, "DQPID_SCENARIOS": str(scenarios)}
        try:
            up = subprocess.run([*compose, "up", "--no-build", *pull], capture_output=True,
                                text=True, env=env, timeout=900, check=False,
                                stdin=subprocess.DEVNULL)
            codes = _exit_codes(d.docker)
            volume = d.docker("volume", "inspect", "-f", "{{.Mountpoint}}", f"{PROJECT}_runs")
            out = work / "runs"
            shutil.copytree(Path(volume.strip()) / PROFILE, out)
        finally:
            subprocess.run([*compose, "down", "-v", "--remove-orphans"], capture_output=True,
                           env=env, timeout=300, check=False, stdin=subprocess.DEVNULL)
    return ComposeRun(up, codes, out, scenario)


@pytest.fixture(scope="module")
def recording(compose_run: ComposeRun) -> RunRecording:
    return read_run(compose_run.out / "run.mcap")


def test_compose_up_ends_with_every_service_exited_zero(compose_run: ComposeRun) -> None:
    log = compose_run.up.stdout[-6000:] + compose_run.up.stderr[-3000:]
    assert compose_run.up.returncode == 0, log
    assert set(compose_run.exit_codes) == CONTAINERS, log
    assert compose_run.exit_codes == dict.fromkeys(CONTAINERS, 0), log


def test_the_recording_in_the_volume_holds_the_whole_run(recording: RunRecording) -> None:
    assert recording.complete and recording.lost_bytes == 0
    assert recording.metadata.run_id == PROFILE
    assert recording.metadata.scenario_name == PROFILE
    ticks = STEPS * 10  # husky: 10 control ticks per learning step
    assert len(recording.of_type(PlantState)) == ticks
    assert len(recording.of_type(GainCommand)) == STEPS
    assert len(recording.of_type(StepResult)) == STEPS + 1  # step 0 .. STEPS
    assert {s.step for s in recording.of_type(AgentStatus)} >= set(range(STEPS))
    assert recording.dropped == {} and recording.undecodable == {}


def test_the_recording_declares_every_schema(compose_run: ComposeRun) -> None:
    with (compose_run.out / "run.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {s.name for s in summary.schemas.values()}
    assert {"dqpid.PlantState", "dqpid.GainCommand", "dqpid.StepResult", "dqpid.AgentStatus",
            "dqpid.RunMetadata", "dqpid.ReplayInsert", "foxglove.PoseInFrame"} <= names


def test_summary_equals_the_in_process_run(compose_run: ComposeRun) -> None:
    summary = json.loads((compose_run.out / "summary.json").read_text())
    assert summary["failed"] is None
    assert summary["run_id"] == PROFILE and summary["steps"] == STEPS
    assert summary["recording"]["complete"] is True
    assert {k: v["exit_code"] for k, v in summary["services"].items()} == {
        "logger0": 0, "replay0": 0, "plant0": 0, "agent0": 0}
    reference = run_inprocess(compose_run.scenario).summary
    for signal in ("metrics", "metrics_raw"):  # lockstep: bit for bit what `dqpid sim` does
        assert summary[signal] == json.loads(json.dumps(reference[signal])), signal


def test_the_run_folder_holds_scenario_replay_and_checkpoint(compose_run: ComposeRun) -> None:
    out = compose_run.out
    assert (out / "scenario.toml").read_text() == scenario_to_toml(compose_run.scenario)
    assert sorted((out / "replay").glob(f"{PROFILE}-*.seg"))
    assert any((out / "checkpoints" / "agent0").iterdir())
