"""docker-compose.yml is what services/supervisor/compose.py makes of scenarios/, and its commands
are valid command lines of the services they start (no docker needed)."""

from __future__ import annotations

import importlib
from pathlib import Path

import msgspec
import pytest
import yaml

from dqpid.cli import build_parser as cli_parser
from dqpid.schemas.scenario import ServicesConfig, load_scenario
from dqpid.services.supervisor.compose import (
    LISTEN,
    SECRETS_HOST,
    compose_text,
    profile_services,
    retarget,
    scenarios_in,
    secret_files,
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
            # The router is the run's hub (every role, its certificate); every other session
            # is a client of it, logged in with its own role from its own secret.
            if cmd[1] == "router":
                assert args.listen == [LISTEN], name
                assert args.credentials == Path("/run/secrets/credentials.json"), name
                assert (args.tls_cert, args.tls_key) == ("/run/secrets/hub.pem",
                                                         "/run/secrets/hub.key"), name
            else:
                assert args.listen == [] and args.mode == "client", name
                assert args.connect == [f"tls/{profile}-router:7447"], name
                assert args.credentials == Path(f"/run/secrets/credentials-{args.id}.json")
        else:
            args = cli_parser().parse_args(cmd)
            assert args.command == "run" and not args.insecure, name
            if args.prepare:  # writes the scenario only: no secret lands in the volume
                assert args.connect == [] and args.credentials is None, name
            else:
                assert args.external, name
                assert args.connect == [f"tls/{profile}-router:7447"], name
                assert args.credentials == Path("/run/secrets/credentials-supervisor.json")


def test_each_container_is_granted_only_its_own_secrets() -> None:
    shipped = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    defined = shipped["secrets"]
    for profile in PROFILES:
        services = {name.removeprefix(f"{profile}-"): body
                    for name, body in shipped["services"].items()
                    if body.get("profiles") == [profile]}
        assert "prepare" in services and "supervisor" in services
        grants: dict[str, list[str]] = {}
        for sid, body in services.items():
            targets = [g["target"] for g in body.get("secrets", [])]
            role = {"prepare": None, "router": "router0"}.get(sid, sid)
            assert targets == list(() if role is None else secret_files(role)), sid
            for grant in body.get("secrets", []):
                source = defined[grant["source"]]["file"]
                assert source == f"{SECRETS_HOST}/{profile}/{grant['target']}"
                grants.setdefault(grant["target"], []).append(sid)
        # Only the CA (a certificate, no secret) is shared; each password file has one reader.
        assert {t: len(s) for t, s in grants.items() if len(s) > 1} == {
            "ca.pem": len(services) - 1}  # every container but prepare


def test_the_secrets_service_writes_into_the_secrets_folder_offline() -> None:
    shipped = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    maker = shipped["services"]["secrets"]
    assert maker["profiles"] == ["secrets"] and maker["network_mode"] == "none"
    assert f"{SECRETS_HOST}:/secrets" in maker["volumes"]
    args = cli_parser().parse_args([*maker["entrypoint"][1:], "husky"])
    assert args.command == "compose-secrets" and args.out == Path("/secrets")
    assert args.profiles == ["husky"]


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
    assert services["fleet-agent1"]["secrets"] == ("credentials-agent1.json", "ca.pem")
    for name, body in services.items():
        if name not in ("fleet-prepare", "fleet-router"):
            assert body["depends_on"] == {"fleet-prepare": "service_completed_successfully",
                                          "fleet-router": "service_started"}
