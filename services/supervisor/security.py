"""How `dqpid run` secures a run: its hub, TLS, credentials, seal, and what each child gets.

`RunSecurity.make` decides, before the plan is built, where the hub listens and over what:
secured (the default) the supervisor's session is a Zenoh router on the hub that every service
reaches as a client, checking each one's user (a fresh one per process, credentials.py) and
what its role may send (`dqpid.bus.roles`); beyond loopback the hub is a `tls/` endpoint with
a fresh CA (certificates.py), which also signs the live view's certificate when it serves
beyond loopback (wss; its viewers then need credentials.json's `live_token`, which of the
children only the live service gets). With --insecure there is no credential, rule or TLS,
and the services are peers as before. Either way the run has a seal (`dqpid.bus.seal`) whose
token only its processes get, in their environment (`child_env`), never on a command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh

from dqpid.bus import (
    RUN_TOKEN_ENV,
    TLS_CA_ENV,
    TLS_CERT_ENV,
    TLS_KEY_ENV,
    TLS_MUTUAL_ENV,
    Seal,
    TlsFiles,
    env_credentials_file,
    env_tls,
    zenoh_config,
)
from dqpid.bus.roles import credential_rules
from dqpid.bus.run_credentials import (
    LIVE_TOKEN_ENV,
    RunCredentials,
    role_file,
    save_credentials,
)
from dqpid.schemas.live import live_address
from dqpid.schemas.scenario import Scenario
from dqpid.services.supervisor.certificates import (
    HubTls,
    endpoint_host,
    is_loopback,
    served_names,
    write_run_tls,
)
from dqpid.services.supervisor.credentials import (
    INHERITED_ZENOH_ENV,
    child_secrets,
    fresh_credentials,
    supervisor_credentials,
    write_run_credentials,
)
from dqpid.services.supervisor.plan import hub_endpoint


@dataclass
class RunSecurity:
    hub: str  # where the supervisor's session listens
    seal: Seal | None  # None: nothing sealed (an open run with learners started elsewhere)
    hub_tls: HubTls | None = None
    creds: RunCredentials | None = None  # None: --insecure
    users_file: Path | None = None
    insecure: bool = False
    live_tls: tuple[Path, Path] | None = None  # the live view's certificate and key (wss)
    live_ids: frozenset[str] = frozenset()  # the run's live services: they get live_token

    @classmethod
    def make(cls, scenario: Scenario, out_dir: Path, run_id: str, ports: list[int],
             insecure: bool) -> RunSecurity:
        hub = hub_endpoint(scenario, ports, via_hub=not insecure)
        protocol, host, port = endpoint_host(hub)
        names: dict[str, list[str]] = {}
        if not insecure and protocol in ("tcp", "tls") and not is_loopback(host):
            names["hub"] = [host]
            hub = f"tls/{host}:{port}"
        if not insecure and scenario.services.live:
            live_host, _ = live_address(scenario.services.live)
            if not is_loopback(live_host):
                names["live"] = served_names(live_host)
        if not names:
            return cls(hub, Seal.new(), insecure=insecure)
        ca, certs = write_run_tls(out_dir, run_id, names)
        hub_tls = HubTls(ca, *certs["hub"]) if "hub" in certs else None
        return cls(hub, Seal.new(), hub_tls, insecure=insecure, live_tls=certs.get("live"))

    def settle(self, out_dir: Path, processes: list[tuple[str, str]],
               remote: list[tuple[str, str]], unsealed: bool = False) -> None:
        """Once the plan is known: secured, the credentials of `processes` (`secure`); no seal
        (`seal_off`) if some are started elsewhere on an open run (they cannot get the token)
        or `unsealed` (a process that does not seal: a plant of the user's own)."""
        self.live_ids = frozenset(sid for kind, sid in processes if kind == "live")
        if not self.insecure:
            self.secure(out_dir, processes, remote)
        if unsealed or (self.insecure and remote):
            self.seal_off()

    def secure(self, out_dir: Path, processes: list[tuple[str, str]],
               remote: list[tuple[str, str]]) -> None:
        """Fresh credentials for `processes` ((kind, id), the `remote` ones among them),
        written to `out_dir`: credentials.json, the hub's users file, and for each remote
        process credentials-<id>.json, which holds its role only (the one to copy)."""
        tls = (None if self.hub_tls is None
               else {"root_ca_certificate": str(self.hub_tls.ca.relative_to(out_dir))})
        assert self.seal is not None  # made with the run; a later seal_off drops it
        self.creds = fresh_credentials(self.hub, processes, tls, self.seal.hex())
        _, self.users_file = write_run_credentials(out_dir, self.creds)
        for _, sid in remote:  # least privilege for another machine: its role only
            own = msgspec.structs.replace(self.creds, roles={sid: self.creds.role(sid)},
                                          live_token="")
            save_credentials(out_dir / role_file(sid), own)

    def live_args(self) -> list[str]:
        """How the live view admits viewers beyond loopback: with --insecure anyone (`--open`),
        else with live_token (its environment), over wss if the run made it a certificate."""
        if self.insecure:
            return ["--open"]
        if self.live_tls is None:
            return []
        return ["--view-cert", str(self.live_tls[0]), "--view-key", str(self.live_tls[1])]

    def seal_off(self) -> None:
        """No seal (--insecure with remote agents: the run has no way to give them its token,
        so its own processes must take their unsealed messages)."""
        self.seal = None

    def child_env(self, sid: str) -> dict[str, str]:
        """What child `sid` gets in its environment: the run's token and its own role
        (an empty value removes a variable it would otherwise inherit)."""
        env = {RUN_TOKEN_ENV: self.seal.hex() if self.seal is not None else ""}
        if self.creds is not None:
            env.update({k: "" for k in INHERITED_ZENOH_ENV}, **child_secrets(self.creds, sid))
            if sid in self.live_ids:
                env[LIVE_TOKEN_ENV] = self.creds.live_token
        if self.hub_tls is not None:  # a client of the hub checks it with the run's CA
            env.update({k: "" for k in (TLS_CERT_ENV, TLS_KEY_ENV, TLS_MUTUAL_ENV)},
                       **{TLS_CA_ENV: str(self.hub_tls.ca)})
        return env

    def session_config(self, run_id: str, router: str) -> zenoh.Config:
        """The supervisor's session: secured, the hub (a router with the run's rules); open, a
        peer on the hub, or a client of `router` (services.router, a router of the user's)
        with the credentials of the environment, if any."""
        if self.creds is not None and self.users_file is not None:
            return self._hub_config(run_id)
        user, password = supervisor_credentials()
        if router:  # a client of the router, like every service of the run (see plan.py)
            return zenoh_config("client", [], [router], user=user, password=password,
                                tls=env_tls())
        return zenoh_config("peer", [self.hub], [], user=user, password=password,
                            credentials_file=env_credentials_file(), tls=env_tls())

    def _hub_config(self, run_id: str) -> zenoh.Config:
        assert self.creds is not None and self.users_file is not None
        tls = (env_tls() if self.hub_tls is None
               else TlsFiles(cert=str(self.hub_tls.cert), key=str(self.hub_tls.key)))
        return zenoh_config("router", [self.hub], [], credentials_file=str(self.users_file),
                            access_control=credential_rules(self.creds, run_id), tls=tls)
