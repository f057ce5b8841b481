"""A secured run's credentials: fresh per run and role, private files, one role per child."""

from __future__ import annotations

import argparse
import ipaddress
import stat
from pathlib import Path

import pytest
from cryptography import x509

from dqpid.bus import PASSWORD_ENV, USER_ENV, Seal
from dqpid.bus.roles import credential_rules
from dqpid.bus.run_credentials import LIVE_TOKEN_ENV, OBSERVER, load_credentials
from dqpid.cli_common import with_service_overrides
from dqpid.errors import BusError
from dqpid.schemas.scenario import load_scenario
from dqpid.services.runtime import common_parser, join_with_credentials
from dqpid.services.supervisor.credentials import (
    child_secrets,
    fresh_credentials,
    write_run_credentials,
)
from dqpid.services.supervisor.plan import build_plan, ports_needed
from dqpid.services.supervisor.security import RunSecurity
from tests.integration.run_harness import SCENARIOS

PROCESSES = [("logger", "logger0"), ("replay", "replay0"), ("plant", "plant0"),
             ("agent", "agent0")]


def test_every_process_gets_its_own_fresh_role(tmp_path: Path) -> None:
    token = Seal.new().hex()
    creds = fresh_credentials("tcp/127.0.0.1:7447", PROCESSES, None, token)
    again = fresh_credentials("tcp/127.0.0.1:7447", PROCESSES, None, token)
    assert set(creds.roles) == {"supervisor", OBSERVER, *(sid for _, sid in PROCESSES)}
    passwords = [r.password for r in creds.roles.values()]
    assert len(set(passwords)) == len(passwords)
    assert not set(passwords) & {r.password for r in again.roles.values()}  # fresh each run
    assert child_secrets(creds, "plant0") == {USER_ENV: "plant0",
                                              PASSWORD_ENV: creds.roles["plant0"].password}
    rules = credential_rules(creds, "r1")
    named = {u for s in rules["subjects"] for u in s["usernames"]}
    assert named == {r.user for r in creds.roles.values()}


def test_the_files_are_private_and_read_back(tmp_path: Path) -> None:
    creds = fresh_credentials("tcp/127.0.0.1:7447", PROCESSES, None, Seal.new().hex())
    path, users = write_run_credentials(tmp_path, creds)
    for p in (path, users):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert load_credentials(path) == creds
    assert users.read_text().splitlines() == [f"{r.user}:{r.password}"
                                              for r in creds.roles.values()]
    path.write_text('{"hub": 1}')
    with pytest.raises(BusError, match="credentials file"):
        load_credentials(path)


def test_a_service_joins_as_its_role_from_the_credentials_file(tmp_path: Path) -> None:
    creds = fresh_credentials("tcp/10.0.0.1:7447", PROCESSES, {"root_ca_certificate": "ca.pem"},
                              Seal.new().hex())
    path, _ = write_run_credentials(tmp_path, creds)
    args = common_parser("agent", "test").parse_args(["--id", "agent0", "--credentials",
                                                      str(path)])
    seal = join_with_credentials(args)
    assert (args.user, args.password) == ("agent0", creds.roles["agent0"].password)
    assert (args.mode, args.connect) == ("client", ["tcp/10.0.0.1:7447"])
    assert args.tls_ca == str(tmp_path / "ca.pem")
    assert seal is not None and seal.hex() == creds.token
    bad = argparse.Namespace(**{**vars(args), "id": "agent7", "user": None})
    with pytest.raises(BusError, match="no role 'agent7'"):
        join_with_credentials(bad)


def test_a_secured_plan_makes_every_service_a_client_of_the_hub(tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIOS / "husky.toml")
    ports = list(range(20000, 20000 + ports_needed(scenario)))
    plan = build_plan(scenario, tmp_path / "s.toml", tmp_path, "r1", ports, via_hub=True)
    for spec in plan.services:
        argv = list(spec.argv)
        assert argv[argv.index("--mode") + 1] == "client"
        assert argv[argv.index("--connect") + 1] == plan.hub
        assert "--listen" not in argv and "--password" not in argv


@pytest.mark.parametrize(("live", "insecure", "args", "tls"), [
    ("0.0.0.0:8765", False, ["--view-cert", "<live.pem>", "--view-key", "<live.key>"], True),
    ("127.0.0.1:8765", False, [], False),  # loopback: as today, no token, no certificate
    ("0.0.0.0:8765", True, ["--open"], False),  # --insecure: open, as today
])
def test_a_live_view_beyond_loopback_gets_the_runs_token_and_a_certificate(
        tmp_path: Path, live: str, insecure: bool, args: list[str], tls: bool) -> None:
    scenario = with_service_overrides(load_scenario(SCENARIOS / "husky.toml"), live=live)
    ports = list(range(20000, 20000 + ports_needed(scenario)))
    security = RunSecurity.make(scenario, tmp_path, "r1", ports, insecure)
    processes = [*PROCESSES, ("live", "live0"), ("agent", "agent1")]
    security.settle(tmp_path, processes, [("agent", "agent1")])
    files = {"live.pem": tmp_path / "tls" / "live.pem", "live.key": tmp_path / "tls" / "live.key"}
    assert security.live_args() == [str(files[a[1:-1]]) if a.startswith("<") else a
                                    for a in args]
    plan = build_plan(scenario, tmp_path / "s.toml", tmp_path, "r1", ports,
                      via_hub=not insecure, live_args=security.live_args())
    for spec in plan.services:
        assert (spec.argv[-len(args):] == tuple(security.live_args())) == (
            spec.name == "live" and bool(args))
    assert security.hub_tls is None  # the hub stays on loopback over tcp
    assert (tmp_path / "tls").exists() == tls
    if tls:
        ca = x509.load_pem_x509_certificate((tmp_path / "tls" / "ca.pem").read_bytes())
        cert = x509.load_pem_x509_certificate(files["live.pem"].read_bytes())
        cert.verify_directly_issued_by(ca)
        names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert ipaddress.ip_address("127.0.0.1") in names.get_values_for_type(x509.IPAddress)
        assert stat.S_IMODE(files["live.key"].stat().st_mode) == 0o600
    if insecure:
        assert security.creds is None and LIVE_TOKEN_ENV not in security.child_env("live0")
        return
    creds = load_credentials(tmp_path / "credentials.json")
    assert len(creds.live_token) >= 32 and creds.live_token not in (creds.token,)
    assert security.child_env("live0")[LIVE_TOKEN_ENV] == creds.live_token
    assert LIVE_TOKEN_ENV not in security.child_env("plant0")  # only the live view has it
    assert load_credentials(tmp_path / "credentials-agent1.json").live_token == ""
