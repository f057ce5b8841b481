"""docker-compose.yml from the scenarios: one profile per scenario, the supervisor's commands.

    python -m dqpid.services.supervisor.compose scenarios > docker-compose.yml   (make compose)

Each scenario file `scenarios/<p>.toml` becomes the profile `<p>` with the services
`<p>-prepare` (`dqpid run --prepare`: writes /runs/<p>/scenario.toml), `<p>-router`
(`dqpid service router`), then the services of every kind in `dqpid.service_kinds` exactly
as `plan.build_plan` has `dqpid run` start them (run id `<p>`, output folder /runs/<p> in the
`runs` volume), and
`<p>-supervisor` (`dqpid run --external`). Compared with `dqpid run`'s children each service
also gets `--standalone` (repeat "ready" until the start, end at the run's stop, so `up`
returns when the run is over) and is a client of `<p>-router` instead of the supervisor's
hub; the logger waits for the run metadata as long as the supervisor waits for the services
(containers start in no fixed order).

Secured as `dqpid run` is, with Compose secrets: `dqpid compose-secrets` (compose_secrets.py;
in the image: `docker compose run --rm secrets`) writes fresh credentials for every role of a
profile, a CA and the router's certificate for `<p>-router` into the host folder
${DQPID_SECRETS:-./secrets}/<p>/, and each service is granted only its own files
(`secret_files`), which Compose mounts read-only under /run/secrets/: the router the hub's
(every role's user, for its users file and per-role rules, and the certificate and key it
listens on tls/0.0.0.0:7447 with), every other service and the supervisor its own role's file
and the CA (`--credentials /run/secrets/credentials-<id>.json`). Without the files `up`
fails before the router or any service starts: no profile runs on an open bus. The `runs`
volume holds no secret.

Pure and deterministic: the same scenarios give the same text (tests compare it with the
shipped file). Strings are written as JSON strings, which YAML reads as the same strings.
"""

from __future__ import annotations

import json
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dqpid import topics
from dqpid.bus.run_credentials import CREDENTIALS_FILE, USERS_FILE, role_file
from dqpid.schemas.scenario import Scenario, load_scenario
from dqpid.service_kinds import LOGGER, ROUTER
from dqpid.services.supervisor.plan import ServiceSpec, build_plan, ports_needed
from dqpid.services.supervisor.prepare import every_service
from dqpid.topics import SUPERVISOR_KIND

PORT = 7447
LISTEN = f"tls/0.0.0.0:{PORT}"  # the router's; every other session is a client of it
RUNS = Path("/runs")
SCENARIOS = Path("/opt/dqpid/scenarios")  # in the image; compose mounts ./scenarios there
SECRETS = Path("/run/secrets")  # where Compose mounts the secrets a service is granted
SECRETS_HOST = "${DQPID_SECRETS:-./secrets}"  # the host folder `dqpid compose-secrets` fills
CA_FILE, HUB_CERT, HUB_KEY = "ca.pem", "hub.pem", "hub.key"
# The router's: every role (its users file and rules), the certificate it listens with, and
# the CA that credentials.json names (a certificate, no secret).
HUB_FILES = (CREDENTIALS_FILE, USERS_FILE, HUB_CERT, HUB_KEY, CA_FILE)
ROUTER_ID = f"{ROUTER.name}0"

HEADER = """\
# DQPID under docker compose: one profile per scenario (generated: `make compose`; edit
# services/supervisor/compose.py or the scenarios, not this file).
#
#   docker compose build secrets              # the image (see Dockerfile; offline: ./wheels)
#   docker compose run --rm secrets husky     # fresh credentials for the run: ./secrets/husky/
#   docker compose --profile husky up         # runs scenarios/husky.toml, exits when done
#   docker compose --profile husky ps -a      # husky-supervisor's exit code: the run's
#
# Every container ends with the run; --abort-on-container-exit would stop the run early (an
# agent ends before the supervisor has written the summary).
#
# The run lands in the `runs` volume under /runs/<profile>/ (run.mcap, summary.json,
# scenario.toml, replay/, checkpoints/); a new `up` moves the previous run's files to
# /runs/<profile>/previous-<ns>/. DQPID_SCENARIOS mounts another folder of scenario files,
# DQPID_IMAGE names another image, DQPID_BASE another base image for the build.
#
# Secured like `dqpid run`, with Compose secrets: the `secrets` service (`dqpid compose-secrets
# [PROFILE ...]`, every profile if none is named) writes a new user and password for every
# role, a CA and the router's certificate to DQPID_SECRETS (default ./secrets)/<profile>/
# (0600). Each container is granted only its own files, under /run/secrets/: the router
# every role's user (it checks each session's user and role) and its TLS key, every other
# container its own role and the CA; every link to the router is TLS. Without the files `up`
# fails before the router or any service starts: no profile runs on an open bus. Make them
# afresh before each `up`.
"""

SECRETS_SERVICE = """\
  # --- fresh credentials for the profiles named (default: every one), in DQPID_SECRETS
  secrets:
    <<: *image
    profiles: ["secrets"]
    network_mode: none
    volumes:
      - ${DQPID_SECRETS:-./secrets}:/secrets
      - ${DQPID_SCENARIOS:-./scenarios}:/opt/dqpid/scenarios:ro
    entrypoint: ["dqpid", "compose-secrets", "--scenarios", "/opt/dqpid/scenarios", "--out",
                 "/secrets"]
"""

COMMON = """\
x-dqpid-image: &image
  image: ${DQPID_IMAGE:-dqpid}
  build:
    context: .
    args:
      BASE: ${DQPID_BASE:-python:3.11-slim}
  init: true
  restart: "no"
x-dqpid: &dqpid
  <<: *image
  networks: [dqpid]
  volumes:
    - runs:/runs
    - ${DQPID_SCENARIOS:-./scenarios}:/opt/dqpid/scenarios:ro
"""

FOOTER = """\
volumes:
  runs: {}

networks:
  dqpid: {}
"""


def router_endpoint(profile: str) -> str:
    """Where every session of a profile's run connects: its router, over TLS (the prepare
    service makes the CA and the router's certificate for this name)."""
    return f"tls/{profile}-router:{PORT}"


def secret_files(sid: str) -> tuple[str, ...]:
    """The files of a profile's secrets folder that service `sid` (or "supervisor") is granted:
    the router the hub's, every other its own role's file and the CA."""
    return HUB_FILES if sid == ROUTER_ID else (role_file(sid), CA_FILE)


def secret_name(profile: str, file: str) -> str:
    """Compose's name of a profile's secret file (husky-credentials-agent0-json)."""
    return f"{profile}-{file.replace('.', '-')}"


def as_client(argv: Sequence[str], connect: str) -> list[str]:
    """Arguments of a client of `connect`: no --listen, --mode client, one --connect."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in ("--listen", "--connect", "--mode"):
            next(it)
        else:
            out.append(arg)
    return [*out, "--mode", "client", "--connect", connect]


def retarget(argv: Sequence[str], listen: str, connect: str) -> list[str]:
    """Arguments with other endpoints: every --listen becomes `listen`, every --connect (the
    hub, services.router) the one `connect` (given once)."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in ("--listen", "--connect"):
            pair = [arg, listen if arg == "--listen" else connect]
            next(it)
            if not any(out[i:i + 2] == pair for i in range(0, len(out) - 1)):
                out += pair
        else:
            out.append(arg)
    return out


def service_command(spec: ServiceSpec, scenario: Scenario, router: str,
                    secrets: Path = SECRETS) -> list[str]:
    """`dqpid service <name> ...` for one planned service (its argv after `python -m ...`):
    a client of the router, logged in as its role from its own secret."""
    args = as_client(spec.argv[3:], router)
    args += ["--credentials", str(secrets / role_file(spec.id)), "--standalone"]
    if spec.name == LOGGER.name:
        args += ["--meta-wait-s", str(scenario.services.startup_timeout_s)]
    return ["service", spec.name, *args]


def profile_services(profile: str, scenario: Scenario, runs: Path = RUNS,
                     scenarios: Path = SCENARIOS,
                     secrets: Path = SECRETS) -> dict[str, dict[str, Any]]:
    """The services of one profile, in start order (remote agents too: all run here); `runs`,
    `scenarios` and `secrets` are the folders inside the containers. A body's "secrets" are
    the files of the profile's secrets folder the service is granted."""
    topics.check_id(profile, "profile (scenario file name)")
    scenario = every_service(scenario)
    out = runs / profile
    router = router_endpoint(profile)
    plan = build_plan(scenario, out / "scenario.toml", out, profile,
                      [PORT] * ports_needed(scenario), python="python")
    prepared = {f"{profile}-prepare": "service_completed_successfully"}
    after = {**prepared, f"{profile}-router": "service_started"}
    services: dict[str, dict[str, Any]] = {
        f"{profile}-prepare": {"command": [
            "run", str(scenarios / f"{profile}.toml"), "--out", str(out), "--prepare",
            "--run-id", profile]},
        f"{profile}-router": {"command": [
            "service", ROUTER.name, "--run", profile, "--id", ROUTER_ID, "--listen", LISTEN,
            "--credentials", str(secrets / CREDENTIALS_FILE), "--tls-cert",
            str(secrets / HUB_CERT), "--tls-key", str(secrets / HUB_KEY), "--standalone"],
            "depends_on": prepared, "secrets": secret_files(ROUTER_ID)},
    }
    for spec in plan.services:
        services[f"{profile}-{spec.id}"] = {
            "command": service_command(spec, scenario, router, secrets), "depends_on": after,
            "secrets": secret_files(spec.id)}
    services[f"{profile}-supervisor"] = {
        "command": ["run", str(out / "scenario.toml"), "--out", str(out), "--external",
                    "--run-id", profile, "--connect", router, "--credentials",
                    str(secrets / role_file(SUPERVISOR_KIND))],
        "depends_on": after, "secrets": secret_files(SUPERVISOR_KIND),
    }
    return services


def profile_secrets(profile: str, scenario: Scenario) -> list[str]:
    """The files of a profile's secrets folder its services are granted, each once."""
    files = (f for body in profile_services(profile, scenario).values()
             for f in body.get("secrets", ()))
    return list(dict.fromkeys(files))


def _flow_list(key: str, items: Sequence[str], indent: int, width: int = 100) -> list[str]:
    """`key: ["a", "b", ...]` wrapped at `width`, continuation lines under the first item."""
    head = " " * indent + f"{key}: ["
    lines, line = [], head
    for i, item in enumerate(items):
        token = json.dumps(item) + ("]" if i == len(items) - 1 else ",")
        if line != head and len(line) + 1 + len(token) > width:
            lines.append(line)
            line = " " * len(head) + token
        else:
            line = line + ("" if line == head else " ") + token
    return [*lines, line]


def _service_yaml(name: str, profile: str, body: dict[str, Any]) -> list[str]:
    lines = [f"  {name}:", "    <<: *dqpid", f"    profiles: [{json.dumps(profile)}]"]
    lines += _flow_list("command", body["command"], 4)
    if "depends_on" in body:
        lines.append("    depends_on:")
        lines += [f"      {dep}: {{condition: {condition}}}"
                  for dep, condition in body["depends_on"].items()]
    if body.get("secrets"):
        lines.append("    secrets:")
        lines += [f"      - {{source: {secret_name(profile, f)}, target: {f}}}"
                  for f in body["secrets"]]
    return lines


def _secrets_yaml(profile: str, scenario: Scenario) -> list[str]:
    """The top-level `secrets:` entries of one profile: files of its secrets folder."""
    return [f"  {secret_name(profile, f)}: "
            f"{{file: {json.dumps(f'{SECRETS_HOST}/{profile}/{f}')}}}"
            for f in profile_secrets(profile, scenario)]


def compose_text(scenarios: dict[str, Scenario]) -> str:
    """The whole docker-compose.yml for profile name -> scenario (sorted by name)."""
    lines = [HEADER, COMMON, "services:", SECRETS_SERVICE]
    for profile in sorted(scenarios):
        about = f"  # --- profile {profile}: {scenarios[profile].description}".rstrip()
        lines.append(textwrap.shorten(about, 100, placeholder=" ..."))
        for name, body in profile_services(profile, scenarios[profile]).items():
            lines += _service_yaml(name, profile, body)
        lines.append("")
    lines.append("secrets:")
    for profile in sorted(scenarios):
        lines += [f"  # --- profile {profile}", *_secrets_yaml(profile, scenarios[profile])]
    lines += ["", FOOTER]
    return "\n".join(lines)


def scenarios_in(folder: Path) -> dict[str, Scenario]:
    """Every `*.toml` of a folder by file stem (the profile and run id)."""
    return {p.stem: load_scenario(p) for p in sorted(folder.glob("*.toml"))}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    folder = Path(args[0]) if args else Path("scenarios")
    sys.stdout.write(compose_text(scenarios_in(folder)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
