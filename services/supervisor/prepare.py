"""`dqpid run --prepare`: make a run folder ready for services someone else starts.

It writes DIR/scenario.toml (the effective scenario, overrides applied), first moving an
earlier run's files in DIR to DIR/previous-<wall ns>/ so the new run's services start from
nothing, and, given the hub's endpoint, the run's credentials for every planned service
(external.py supervises the run itself).
"""

from __future__ import annotations

from pathlib import Path

import msgspec

from dqpid.bus import Seal
from dqpid.bus.run_credentials import RunCredentials
from dqpid.schemas.scenario import Scenario, scenario_to_toml
from dqpid.service_kinds import ROUTER
from dqpid.services.supervisor.certificates import endpoint_host, is_loopback, write_hub_tls
from dqpid.services.supervisor.credentials import fresh_credentials, write_run_credentials
from dqpid.services.supervisor.outdir import set_aside_earlier
from dqpid.services.supervisor.plan import build_plan, external_plant_keys, ports_needed


def every_service(scenario: Scenario) -> Scenario:
    """The scenario with remote agents planned like the rest: here every service is external."""
    services = msgspec.structs.replace(scenario.services, remote_agents=False)
    return msgspec.structs.replace(scenario, services=services)


def write_scenario(out_dir: Path, scenario: Scenario) -> Path:
    """DIR/scenario.toml with `scenario` (atomically, and only if it differs: services read it)."""
    path = out_dir / "scenario.toml"
    text = scenario_to_toml(scenario)
    if path.is_file() and path.read_text(encoding="utf-8") == text:
        return path
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


def prepare(scenario: Scenario, out_dir: Path, run_id: str | None = None,
            hub: str | None = None) -> Path:
    """Make DIR ready for a run started elsewhere; the path of DIR/scenario.toml.

    With `hub` (the endpoint of the router every session of the run will be a client of, and
    `run_id`) it also writes the run's credentials (`write_prepared_credentials`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    set_aside_earlier(out_dir)
    path = write_scenario(out_dir, scenario)
    if hub is not None and run_id is not None:
        write_prepared_credentials(scenario, out_dir, run_id, hub)
    return path


def write_prepared_credentials(scenario: Scenario, out_dir: Path, run_id: str,
                               hub: str) -> RunCredentials:
    """DIR/credentials.json (and the users file) for every planned service, the router and
    the supervisor; beyond loopback the hub becomes `tls/` with a CA and certificate made for
    it in DIR/tls/ (the router started with `--credentials` uses them)."""
    planned = every_service(scenario)
    plan = build_plan(planned, out_dir / "scenario.toml", out_dir, run_id,
                      [0] * ports_needed(planned))
    processes = [(s.name, s.id) for s in plan.services] + [(ROUTER.name, f"{ROUTER.name}0")]
    processes += [(k.split("/")[0], k.split("/")[1]) for k in external_plant_keys(scenario)]
    protocol, host, port = endpoint_host(hub)
    tls = None
    if protocol in ("tcp", "tls") and not is_loopback(host):
        files = write_hub_tls(out_dir, host, run_id)
        hub, tls = f"tls/{host}:{port}", {"root_ca_certificate": str(files.ca.relative_to(out_dir))}
    # A plant of one's own speaks the plain protocol (docs/plant-protocol.md): no token, so
    # nothing of the run is sealed.
    token = "" if external_plant_keys(scenario) else Seal.new().hex()
    creds = fresh_credentials(hub, processes, tls, token)
    write_run_credentials(out_dir, creds)
    return creds
