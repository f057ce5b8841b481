"""docker-compose.yml is what services/supervisor/compose.py makes of scenarios/, and its commands
are valid command lines of the services they start (no docker needed)."""

from __future__ import annotations

import importlib
from pathlib import Path

import msgspec
import pytest

from dqpid.cli import build_parser as cli_parser
from dqpid.schemas.scenario import ServicesConfig, load_scenario
from dqpid.services.supervisor.compose import (
    LISTEN,
    compose_text,
    profile_services,
    retarget,
    scenarios_in,
)

REPO = Path(__file__).resolve().parents[2]
PROFILES = sorted(p.stem for p in (REPO / "scenarios").glob("*.toml"))


def test_the_shipped_file_is_the_generated_one() -> None:
    shipped = (REPO / "docker-compose.yml").read_text()
    assert shipped == compose_text(scenarios_in(REPO / "scenarios")), \
        "docker-compose.yml is out of date: run `make compose`"


def test_every_shipped_scenario_is_a_profile() -> None:
    shipped = (REPO / "docker-compose.yml").read_text()
    for profile in PROFILES:
        assert f'profiles: ["{profile}"]' in shipped
        assert f"  {profile}-supervisor:\n" in shipped


def test_retarget_replaces_every_endpoint_and_keeps_the_rest() -> None:
    argv = ["--run", "r", "--listen", "tcp/127.0.0.1:5", "--connect", "tcp/127.0.0.1:4",
            "--connect", "tcp/10.0.0.1:7447", "--out", "/x"]
    assert retarget(argv, "tcp/0.0.0.0:7447", "tcp/r-router:7447") == [
        "--run", "r", "--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/r-router:7447",
        "--out", "/x"]


@pytest.mark.parametrize("profile", PROFILES)
def test_every_command_parses_as_its_service_does(profile: str) -> None:
    scenario = load_scenario(REPO / "scenarios" / f"{profile}.toml")
    for name, body in profile_services(profile, scenario).items():
        cmd = body["command"]
        if cmd[0] == "service":
            parser = importlib.import_module(f"dqpid.services.{cmd[1]}.service").build_parser()
            args = parser.parse_args(cmd[2:])
            assert args.standalone, name
            assert args.run == profile, name
            # The router is the run's hub; every other session is a client of it, logged in
            # with its own role from the run's credentials.
            assert args.credentials == Path(f"/runs/{profile}/credentials.json"), name
            if cmd[1] == "router":
                assert args.listen == [LISTEN], name
            else:
                assert args.listen == [] and args.mode == "client", name
                assert args.connect == [f"tls/{profile}-router:7447"], name
        else:
            args = cli_parser().parse_args(cmd)
            assert args.command == "run" and (args.prepare or args.external), name
            assert args.connect == [f"tls/{profile}-router:7447"] and not args.insecure, name


def test_a_fleet_profile_has_a_plant_and_an_agent_per_pair() -> None:
    scenario = load_scenario(REPO / "scenarios" / "husky.toml")
    fleet = msgspec.structs.replace(scenario, services=ServicesConfig(plants=2,
                                                                      replay_scope="all"))
    services = profile_services("fleet", fleet)
    assert list(services) == ["fleet-prepare", "fleet-router", "fleet-logger0", "fleet-replay0",
                              "fleet-plant0", "fleet-plant1", "fleet-agent0", "fleet-agent1",
                              "fleet-supervisor"]
    agent1 = services["fleet-agent1"]["command"]
    assert agent1[agent1.index("--plant-id") + 1] == "plant1"
    assert "--replay-scope" not in agent1  # the agent reads it from the scenario file
    assert agent1[agent1.index("--connect") + 1] == "tls/fleet-router:7447"
    for name, body in services.items():
        if name not in ("fleet-prepare", "fleet-router"):
            assert body["depends_on"] == {"fleet-prepare": "service_completed_successfully",
                                          "fleet-router": "service_started"}
