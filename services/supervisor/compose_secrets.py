"""`dqpid compose-secrets`: fresh credentials for docker compose profiles, as Compose secrets.

    dqpid compose-secrets [PROFILE ...] [--scenarios scenarios] [--out secrets]
    docker compose run --rm secrets [PROFILE ...]          (the same, in the image)

For each profile (a scenario file's stem) it writes OUT/<profile>/ (0700, every file 0600):

- `credentials.json` and `zenoh-users.txt`: every role of the run (the supervisor, the router,
  each service, the observer) with a new user and password, and the run's seal token; the
  router's (its users file and per-role rules: it must know every password to check them);
- `hub.pem`, `hub.key`: the router's certificate for `<profile>-router` and its key, signed
  by a CA made here whose key is never written;
- `ca.pem`: that CA, which every client checks the router with;
- `credentials-<id>.json` for every other role: that role only, the run's token and the CA
  (relative path `ca.pem`, which Compose mounts beside it); the file a service is given.

Which container is granted which file is `compose.secret_files`. The folder of a profile is
written beside its old one and swapped in whole, so a set is never half old, half new. Run as
root (in the image) the files are handed to the owner of OUT, so the user who made the folder
can replace or delete them.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path

import msgspec

from dqpid.bus.run_credentials import (
    RunCredentials,
    role_file,
    save_credentials,
    write_private,
)
from dqpid.bus.seal import Seal
from dqpid.errors import ConfigError
from dqpid.schemas.scenario import Scenario
from dqpid.services.supervisor.certificates import endpoint_host, hub_tls_pem
from dqpid.services.supervisor.compose import (
    CA_FILE,
    HUB_CERT,
    HUB_KEY,
    ROUTER_ID,
    router_endpoint,
    scenarios_in,
)
from dqpid.services.supervisor.credentials import fresh_credentials, write_run_credentials
from dqpid.services.supervisor.external import every_service
from dqpid.services.supervisor.plan import build_plan, external_plant_keys, ports_needed


def profile_processes(profile: str, scenario: Scenario) -> list[tuple[str, str]]:
    """(kind, id) of every process of a profile's run: its services, the router, and a plant
    of the user's own (which joins with its role's file)."""
    planned = every_service(scenario)
    plan = build_plan(planned, Path("scenario.toml"), Path("."), profile,
                      [0] * ports_needed(planned))
    processes = [(s.name, s.id) for s in plan.services] + [("router", ROUTER_ID)]
    return processes + [(k.split("/")[0], k.split("/")[1])
                        for k in external_plant_keys(scenario)]


def write_profile_secrets(folder: Path, profile: str, scenario: Scenario) -> RunCredentials:
    """The files of one profile's secrets in `folder` (a new one); the credentials written."""
    folder.mkdir(mode=0o700, parents=True)
    hub = router_endpoint(profile)
    ca, cert, key = hub_tls_pem(endpoint_host(hub)[1], profile)
    for name, data in ((CA_FILE, ca), (HUB_CERT, cert), (HUB_KEY, key)):
        write_private(folder / name, data)
    # A plant of one's own speaks the plain protocol (docs/plant-protocol.md): no token, so
    # nothing of the run is sealed (as `dqpid run` does).
    token = "" if external_plant_keys(scenario) else Seal.new().hex()
    creds = fresh_credentials(hub, profile_processes(profile, scenario),
                              {"root_ca_certificate": CA_FILE}, token)
    write_run_credentials(folder, creds)
    for sid, role in creds.roles.items():
        if sid != ROUTER_ID:  # the router reads credentials.json, every role
            save_credentials(folder / role_file(sid),
                             msgspec.structs.replace(creds, roles={sid: role}))
    return creds


def _hand_to(owner: os.stat_result, folder: Path) -> None:
    """Give `folder` and its files to `owner` (made by root in a container for a host user)."""
    for path in (folder, *folder.iterdir()):
        os.chown(path, owner.st_uid, owner.st_gid)


def make_secrets(out: Path, profiles: dict[str, Scenario]) -> dict[str, RunCredentials]:
    """Fresh secrets for each profile in OUT/<profile>/, each folder swapped in whole."""
    out.mkdir(parents=True, exist_ok=True)
    owner = out.stat()
    made = {}
    for profile, scenario in profiles.items():
        final, stamp = out / profile, time.time_ns()
        fresh, old = out / f".{profile}.new-{stamp}", out / f".{profile}.old-{stamp}"
        made[profile] = write_profile_secrets(fresh, profile, scenario)
        if os.geteuid() == 0 and owner.st_uid != 0:
            _hand_to(owner, fresh)
        if final.exists() or final.is_symlink():
            final.rename(old)
        fresh.rename(final)
        if old.exists():
            shutil.rmtree(old)
    return made


def chosen_profiles(folder: Path, names: Sequence[str]) -> dict[str, Scenario]:
    """The scenarios of `folder` by profile, only `names` if any (ConfigError: unknown)."""
    if not folder.is_dir():
        raise ConfigError(f"--scenarios {folder}: not a folder")
    every = scenarios_in(folder)
    unknown = sorted(set(names) - set(every))
    if unknown:
        raise ConfigError(f"no scenario file for profile {', '.join(unknown)} in {folder} "
                          f"(profiles: {', '.join(sorted(every)) or 'none'})")
    return {name: every[name] for name in names} if names else every
