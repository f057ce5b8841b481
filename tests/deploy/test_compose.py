"""The shipped Dockerfile and docker-compose.yml, for real: short runs under docker compose.

One module fixture does the slow part once: a private dockerd, a base image from Debian
packages (debootstrap, cached as a tarball between runs), the project image built from a host
wheelhouse with `--network none`, then, as the README says, `docker compose run --rm secrets P`
(fresh credentials into DQPID_SECRETS) and `docker compose --profile P up` on the shipped
compose file with short scenario files mounted as the scenarios folder (DQPID_SCENARIOS) and
the compose network put inside 198.19.0.0/16: `husky` (20 steps) twice, the second `up` must
start afresh; `husky-fleet` (10 steps, two plant/agent pairs sharing one replay) once, after an
`up` without its secrets, which must fail before the router or any service starts. Each run
folder is copied out of the `runs` volume and each container's secret mounts are read, then
everything is taken down and dockerd is stopped before the tests look at the copies.

Needs root and dockerd, docker, docker-compose, debootstrap (.ci/run installs docker.io,
docker-compose and debootstrap). About 1.5 min from nothing (debootstrap), 0.5 min with the
cached tarball, where dockerd can use overlay2; several minutes on vfs.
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
from dqpid.services.supervisor.compose import secret_files
from tests.deploy.docker_harness import (
    REPO,
    SUBNET,
    Dockerd,
    base_tarball,
    build_context,
    compose_command,
    dockerd,
)

pytestmark = [pytest.mark.integration, pytest.mark.docker, pytest.mark.slow,
              pytest.mark.timeout(3600)]

PROJECT = "dqpidtest"
TAG = "dqpid-test:compose"
STEPS = {"husky": 20, "husky-fleet": 10}
SERVICES = {"husky": {"prepare", "router", "logger0", "replay0", "plant0", "agent0",
                      "supervisor"},
            "husky-fleet": {"prepare", "router", "logger0", "replay0", "plant0", "plant1",
                            "agent0", "agent1", "supervisor"}}


@dataclass(frozen=True)
class ComposeRun:
    up: subprocess.CompletedProcess[str]
    exit_codes: dict[str, int]  # service name without the profile prefix -> exit code
    out: Path  # a copy of /runs/<profile> from the volume, taken after this `up`
    scenario: Scenario
    secrets: dict[str, dict[str, str]]  # service -> its mounts under /run/secrets -> source
    credentials: bytes  # the profile's credentials.json this `up` ran with

    def log(self) -> str:
        return self.up.stdout[-6000:] + self.up.stderr[-3000:]


def _needs() -> str | None:
    if os.geteuid() != 0:
        return "needs root (dockerd, debootstrap)"
    tools = ("dockerd", "docker", "docker-compose", "debootstrap")
    missing = [t for t in tools if shutil.which(t) is None]
    return f"missing {', '.join(missing)} (apt-get install docker.io docker-compose " \
           "debootstrap)" if missing else None


def _override(path: Path) -> Path:
    path.write_text(f"networks:\n  dqpid:\n    ipam:\n      config:\n"
                    f"        - subnet: {SUBNET}\n")
    return path


def _containers(docker: Callable[..., str], profile: str) -> dict[str, str]:
    """Service name without the profile prefix -> container id, of the profile's services."""
    out = docker("ps", "-a", "--filter", f"label=com.docker.compose.project={PROJECT}",
                 "--format", '{{.Label "com.docker.compose.service"}} {{.ID}}')
    found = {}
    for line in out.split("\n"):
        service, _, cid = line.strip().partition(" ")
        if service.removeprefix(f"{profile}-") in SERVICES[profile]:
            found[service.removeprefix(f"{profile}-")] = cid
    return found


def _exit_codes(docker: Callable[..., str], profile: str) -> dict[str, int]:
    return {name: int(docker("inspect", "-f", "{{.State.ExitCode}}", cid).strip())
            for name, cid in _containers(docker, profile).items()}


def _secret_mounts(docker: Callable[..., str], profile: str) -> dict[str, dict[str, str]]:
    mounts = {}
    for name, cid in _containers(docker, profile).items():
        every = json.loads(docker("inspect", "-f", "{{json .Mounts}}", cid))
        mounts[name] = {m["Destination"]: m["Source"] for m in every
                        if m["Destination"].startswith("/run/secrets/")}
    return mounts


def _make_secrets(compose: list[str], env: dict[str, str], profile: str) -> None:
    made = subprocess.run([*compose, "run", "--rm", "secrets", profile], capture_output=True,
                          text=True, env=env, timeout=300, check=False,
                          stdin=subprocess.DEVNULL)
    assert made.returncode == 0, made.stdout[-3000:] + made.stderr[-3000:]


def _scenario(profile: str, folder: Path) -> Scenario:
    sc = with_overrides(load_scenario(REPO / "scenarios" / f"{profile}.toml"),
                        steps=STEPS[profile])
    (folder / f"{profile}.toml").write_text(scenario_to_toml(sc))
    return sc


def _compose_up(compose: list[str], env: dict[str, str],
                profile: str) -> subprocess.CompletedProcess[str]:
    pull = ["--pull", "never"] if compose[:2] == ["docker", "compose"] else []
    return subprocess.run([*compose, "--profile", profile, "up", "--no-build", *pull],
                          capture_output=True, text=True, env=env, timeout=900, check=False,
                          stdin=subprocess.DEVNULL)


def _up(d: Dockerd, compose: list[str], env: dict[str, str], profile: str, scenario: Scenario,
        copy_to: Path) -> ComposeRun:
    _make_secrets(compose, env, profile)
    credentials = (Path(env["DQPID_SECRETS"]) / profile / "credentials.json").read_bytes()
    up = _compose_up(compose, env, profile)
    volume = d.docker("volume", "inspect", "-f", "{{.Mountpoint}}", f"{PROJECT}_runs").strip()
    shutil.copytree(Path(volume) / profile, copy_to)
    return ComposeRun(up, _exit_codes(d.docker, profile), copy_to, scenario,
                      _secret_mounts(d.docker, profile), credentials)


def _started(d: Dockerd, profile: str) -> set[str]:
    """The profile's services whose container ever started."""
    return {name for name, cid in _containers(d.docker, profile).items()
            if not d.docker("inspect", "-f", "{{.State.StartedAt}}", cid).startswith("0001-")}


@dataclass(frozen=True)
class Refused:
    up: subprocess.CompletedProcess[str]  # `up` of a profile whose secrets were not made
    started: set[str]  # its services whose container started anyway


@dataclass(frozen=True)
class ComposeWorld:
    runs: dict[str, ComposeRun]  # "husky", "husky-again" (its second `up`), "husky-fleet"
    refused: Refused  # husky-fleet's `up` before its secrets were made


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> ComposeWorld:
    why = _needs()
    if why:
        pytest.skip(why)
    work = tmp_path_factory.mktemp("docker")
    folder = work / "scenarios"
    folder.mkdir()
    scenarios = {p: _scenario(p, folder) for p in STEPS}
    done: dict[str, ComposeRun] = {}
    with dockerd() as d:
        base = d.import_base(base_tarball(work))
        context = work / "context"
        context.mkdir()
        d.build(build_context(context), TAG, base)
        compose = [*compose_command(d.env), "-f", str(REPO / "docker-compose.yml"),
                   "-f", str(_override(work / "override.yml")), "-p", PROJECT]
        env = {**d.env, "DQPID_IMAGE": TAG, "DQPID_SCENARIOS": str(folder),
               "DQPID_SECRETS": str(work / "secrets")}
        try:
            for name in ("husky", "husky-again"):
                done[name] = _up(d, compose, env, "husky", scenarios["husky"], work / name)
            refused = Refused(_compose_up(compose, env, "husky-fleet"),
                              _started(d, "husky-fleet"))
            subprocess.run([*compose, "--profile", "husky-fleet", "down"], capture_output=True,
                           env=env, timeout=300, check=False, stdin=subprocess.DEVNULL)
            done["husky-fleet"] = _up(d, compose, env, "husky-fleet", scenarios["husky-fleet"],
                                      work / "husky-fleet")
        finally:
            for profile in STEPS:
                subprocess.run([*compose, "--profile", profile, "down", "-v", "--remove-orphans"],
                               capture_output=True, env=env, timeout=300, check=False,
                               stdin=subprocess.DEVNULL)
    return ComposeWorld(done, refused)


@pytest.fixture(scope="module")
def runs(world: ComposeWorld) -> dict[str, ComposeRun]:
    return world.runs


@pytest.fixture(scope="module")
def compose_run(runs: dict[str, ComposeRun]) -> ComposeRun:
    return runs["husky"]


@pytest.fixture(scope="module")
def recording(compose_run: ComposeRun) -> RunRecording:
    return read_run(compose_run.out / "run.mcap")


@pytest.mark.parametrize("name", ["husky", "husky-again", "husky-fleet"])
def test_compose_up_ends_with_every_service_exited_zero(runs: dict[str, ComposeRun],
                                                        name: str) -> None:
    run = runs[name]
    profile = name.removesuffix("-again")
    assert run.up.returncode == 0, run.log()
    assert run.exit_codes == dict.fromkeys(SERVICES[profile], 0), run.log()


def test_the_recording_in_the_volume_holds_the_whole_run(recording: RunRecording) -> None:
    assert recording.complete and recording.lost_bytes == 0
    assert recording.metadata.run_id == "husky"
    assert recording.metadata.scenario_name == "husky"
    steps = STEPS["husky"]
    assert len(recording.of_type(PlantState)) == steps * 10  # 10 control ticks per step
    assert len(recording.of_type(GainCommand)) == steps
    assert len(recording.of_type(StepResult)) == steps + 1  # step 0 .. steps
    assert {s.step for s in recording.of_type(AgentStatus)} >= set(range(steps))
    assert recording.dropped == {} and recording.undecodable == {}


def test_the_recording_declares_every_schema(compose_run: ComposeRun) -> None:
    with (compose_run.out / "run.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {s.name for s in summary.schemas.values()}
    assert {"dqpid.PlantState", "dqpid.GainCommand", "dqpid.StepResult", "dqpid.AgentStatus",
            "dqpid.RunMetadata", "dqpid.ReplayStats", "foxglove.PoseInFrame"} <= names


def test_summary_equals_the_in_process_run(compose_run: ComposeRun) -> None:
    summary = json.loads((compose_run.out / "summary.json").read_text())
    assert summary["failed"] is None
    assert summary["run_id"] == "husky" and summary["steps"] == STEPS["husky"]
    assert summary["recording"]["complete"] is True
    assert {k: v["exit_code"] for k, v in summary["services"].items()} == {
        "logger0": 0, "replay0": 0, "plant0": 0, "agent0": 0}
    reference = run_inprocess(compose_run.scenario).summary
    for signal in ("metrics", "metrics_raw"):  # lockstep: bit for bit what `dqpid sim` does
        assert summary[signal] == json.loads(json.dumps(reference[signal])), signal


def test_the_run_folder_holds_scenario_replay_and_checkpoint(compose_run: ComposeRun) -> None:
    out = compose_run.out
    assert (out / "scenario.toml").read_text() == scenario_to_toml(compose_run.scenario)
    assert sorted((out / "replay").glob("husky-*.seg"))
    assert any((out / "checkpoints" / "agent0").iterdir())


def test_a_second_up_starts_afresh_and_keeps_the_first_run_aside(
    runs: dict[str, ComposeRun],
) -> None:
    first, again = runs["husky"].out, runs["husky-again"].out
    aside = [p for p in again.iterdir() if p.name.startswith("previous-")]
    assert len(aside) == 1
    assert (aside[0] / "run.mcap").read_bytes() == (first / "run.mcap").read_bytes()
    summary = json.loads((again / "summary.json").read_text())
    assert summary["services"]["replay0"]["starts"] == ["recovered 0 transitions"]
    assert summary["metrics"] == json.loads((first / "summary.json").read_text())["metrics"]


def test_the_fleet_runs_two_pairs_across_containers(runs: dict[str, ComposeRun]) -> None:
    summary = json.loads((runs["husky-fleet"].out / "summary.json").read_text())
    assert summary["failed"] is None and summary["recording"]["complete"] is True
    steps = STEPS["husky-fleet"]
    for plant in ("plant0", "plant1"):
        entry = summary["plants"][plant]
        cov = entry["recording"]
        assert cov["ticks_recorded"] == cov["ticks_expected"] == steps * 10
        assert cov["missing_ticks"] == []
        assert entry["command_steps_recorded"] == steps


@pytest.mark.parametrize("name", ["husky", "husky-fleet"])
def test_each_container_gets_only_its_own_secrets(runs: dict[str, ComposeRun],
                                                  name: str) -> None:
    run = runs[name]
    folder = run.out.parent / "secrets" / name
    for service in SERVICES[name]:
        role = {"prepare": None, "router": "router0"}.get(service, service)
        files = () if role is None else secret_files(role)
        assert run.secrets[service] == {f"/run/secrets/{f}": str(folder / f) for f in files}, \
            service


def test_the_runs_volume_holds_no_secret(runs: dict[str, ComposeRun]) -> None:
    for run in runs.values():
        leaked = [p for p in run.out.rglob("*")
                  if p.name.startswith("credentials") or p.suffix in (".key", ".pem")
                  or p.name == "zenoh-users.txt"]
        assert leaked == []


def test_every_up_runs_with_fresh_credentials(runs: dict[str, ComposeRun]) -> None:
    first = json.loads(runs["husky"].credentials)["roles"]
    again = json.loads(runs["husky-again"].credentials)["roles"]
    assert set(first) == set(again)
    assert all(first[r]["password"] != again[r]["password"] for r in first)


def test_without_its_secrets_a_profile_does_not_start(world: ComposeWorld) -> None:
    assert world.refused.up.returncode != 0
    assert world.refused.started <= {"prepare"}  # it writes scenario.toml only; no bus
