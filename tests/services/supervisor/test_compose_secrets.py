"""`dqpid compose-secrets`: a profile's Compose secrets, one file per role, fresh every time."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import msgspec
import pytest
from cryptography import x509

from dqpid.bus.run_credentials import OBSERVER, load_credentials
from dqpid.cli import main as cli_main
from dqpid.schemas.scenario import ServicesConfig, load_scenario
from dqpid.services.runtime import common_parser, join_with_credentials
from dqpid.services.supervisor.compose import profile_secrets, profile_services, scenarios_in
from dqpid.services.supervisor.compose_secrets import (
    chosen_profiles,
    make_secrets,
    write_profile_secrets,
)
from dqpid.services.supervisor.external import ExternalSupervisor
from tests.integration.run_harness import SCENARIOS

HUSKY = load_scenario(SCENARIOS / "husky.toml")
HUB_FILES = ["ca.pem", "credentials.json", "hub.key", "hub.pem", "zenoh-users.txt"]


def _roles(sids: list[str]) -> list[str]:
    return sorted(f"credentials-{sid}.json" for sid in sids)


def test_a_profile_gets_the_hubs_files_and_one_file_per_role(tmp_path: Path) -> None:
    creds = write_profile_secrets(tmp_path / "husky", "husky", HUSKY)
    folder = tmp_path / "husky"
    assert set(creds.roles) == {"supervisor", "logger0", "replay0", "plant0", "agent0",
                                "router0", OBSERVER}
    assert creds.hub == "tls/husky-router:7447"
    others = sorted(set(creds.roles) - {"router0"})  # the router reads credentials.json
    assert sorted(p.name for p in folder.iterdir()) == sorted(HUB_FILES + _roles(others))
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in folder.iterdir())
    assert load_credentials(folder / "credentials.json") == creds
    users = (folder / "zenoh-users.txt").read_text().splitlines()
    assert users == [f"{r.user}:{r.password}" for r in creds.roles.values()]
    for sid in others:  # that role only, with the run's hub, token and CA
        own = load_credentials(folder / f"credentials-{sid}.json")
        assert own == msgspec.structs.replace(creds, roles={sid: creds.roles[sid]})
        assert own.tls == {"root_ca_certificate": "ca.pem"} and own.token == creds.token != ""


def test_the_routers_certificate_is_for_its_service_name_and_signed_by_the_ca(
    tmp_path: Path,
) -> None:
    write_profile_secrets(tmp_path / "p", "husky", HUSKY)
    ca = x509.load_pem_x509_certificate((tmp_path / "p" / "ca.pem").read_bytes())
    hub = x509.load_pem_x509_certificate((tmp_path / "p" / "hub.pem").read_bytes())
    hub.verify_directly_issued_by(ca)
    names = hub.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.DNSName) == ["husky-router"]


def test_every_file_compose_grants_is_written(tmp_path: Path) -> None:
    profiles = scenarios_in(SCENARIOS)
    make_secrets(tmp_path, profiles)
    for profile, scenario in profiles.items():
        granted = profile_secrets(profile, scenario)
        assert granted and all((tmp_path / profile / f).is_file() for f in granted), profile


def test_each_service_is_granted_its_own_role_and_no_other_password(tmp_path: Path) -> None:
    fleet = msgspec.structs.replace(HUSKY, services=ServicesConfig(plants=2,
                                                                   replay_scope="all"))
    creds = write_profile_secrets(tmp_path / "f", "f", fleet)
    for name, body in profile_services("f", fleet, secrets=tmp_path / "f").items():
        sid = name.removeprefix("f-")
        granted = body.get("secrets", ())
        if sid == "prepare":
            assert granted == ()
            continue
        passwords = {r.password for f in granted if f.endswith(".json")
                     for r in load_credentials(tmp_path / "f" / f).roles.values()}
        if sid == "router":  # the hub checks every user
            assert passwords == {r.password for r in creds.roles.values()}
        else:
            assert passwords == {creds.roles[sid].password}, name


def test_secrets_are_fresh_each_time_and_replace_the_folder_whole(tmp_path: Path) -> None:
    first = make_secrets(tmp_path, {"husky": HUSKY})["husky"]
    ca = (tmp_path / "husky" / "ca.pem").read_bytes()
    (tmp_path / "husky" / "stale.txt").write_text("from before")
    again = make_secrets(tmp_path, {"husky": HUSKY})["husky"]
    assert not {r.password for r in first.roles.values()} & \
        {r.password for r in again.roles.values()}
    assert first.token != again.token
    assert (tmp_path / "husky" / "ca.pem").read_bytes() != ca
    assert sorted(p.name for p in tmp_path.iterdir()) == ["husky"]  # nothing half-made left
    assert not (tmp_path / "husky" / "stale.txt").exists()


def test_a_plant_of_ones_own_gets_a_role_and_nothing_is_sealed(tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIOS / "first-order.toml")
    creds = write_profile_secrets(tmp_path / "fo", "first-order", scenario)
    assert "plant0" in creds.roles and creds.token == ""
    assert (tmp_path / "fo" / "credentials-plant0.json").is_file()
    assert not any(n.endswith("-plant0") for n in profile_services("first-order", scenario))


@pytest.mark.skipif(os.geteuid() != 0, reason="chown needs root")
def test_made_as_root_the_files_belong_to_the_owner_of_the_folder(tmp_path: Path) -> None:
    out = tmp_path / "secrets"
    out.mkdir()
    os.chown(out, 4321, 4321)
    make_secrets(out, {"husky": HUSKY})
    assert {(p.stat().st_uid, p.stat().st_gid) for p in (out / "husky", *out.glob("husky/*"))} \
        == {(4321, 4321)}


def test_a_service_joins_with_its_secret_and_the_ca_beside_it(tmp_path: Path) -> None:
    creds = write_profile_secrets(tmp_path / "s", "husky", HUSKY)
    args = common_parser("agent", "").parse_args(
        ["--run", "husky", "--id", "agent0", "--credentials",
         str(tmp_path / "s" / "credentials-agent0.json")])
    seal = join_with_credentials(args)
    assert (args.user, args.password) == ("agent0", creds.roles["agent0"].password)
    assert args.mode == "client" and args.connect == ["tls/husky-router:7447"]
    assert args.tls_ca == str(tmp_path / "s" / "ca.pem")
    assert seal is not None and seal.hex() == creds.token


def test_the_external_supervisor_logs_in_with_its_own_secret(tmp_path: Path) -> None:
    creds = write_profile_secrets(tmp_path / "s", "husky", HUSKY)
    sup = ExternalSupervisor(HUSKY, tmp_path / "run", "husky",
                             connect=["tls/husky-router:7447"], progress=False,
                             credentials=tmp_path / "s" / "credentials-supervisor.json")
    assert sup.creds is not None and set(sup.creds.roles) == {"supervisor"}
    assert sup.creds.roles["supervisor"] == creds.roles["supervisor"]
    assert sup.creds_dir == tmp_path / "s" and not sup.insecure
    assert not (tmp_path / "run" / "credentials.json").exists()


def test_unknown_profiles_and_misplaced_flags_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(Exception, match="no scenario file for profile nope"):
        chosen_profiles(SCENARIOS, ["nope"])
    code = cli_main(["compose-secrets", "nope", "--scenarios", str(SCENARIOS), "--out",
                     str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "profile nope" in err
    code = cli_main(["run", str(SCENARIOS / "husky.toml"), "--out", str(tmp_path / "r"),
                     "--credentials", str(tmp_path / "c.json")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--credentials FILE is for --external" in err
    assert cli_main(["compose-secrets", "husky", "--scenarios", str(SCENARIOS), "--out",
                     str(tmp_path / "sec")]) == 0
    assert "husky: fresh credentials for supervisor" in capsys.readouterr().out
