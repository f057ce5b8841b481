"""The supervisor's Zenoh credentials: a secured run's fresh ones, or a router's user.

`dqpid run` (without --insecure) makes a user and password for every process of the run, the
hub's users file and access rules (`dqpid.bus.roles`), and writes them to the run folder
(credentials.json, 0600; `dqpid.bus.run_credentials`); each child gets only its own role in
its environment. Where a router lets only the supervisor start and stop a run (`dqpid service router
--supervisor-user`), the supervisor logs in with a user of its own; its children are started
without these variables (process.py), so no service can act as the supervisor.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterable
from pathlib import Path

from dqpid.bus import (
    CREDENTIALS_FILE_ENV,
    PASSWORD_ENV,
    USER_ENV,
    env_credentials,
)
from dqpid.bus.run_credentials import (
    CREDENTIALS_FILE,
    OBSERVER,
    USERS_FILE,
    Role,
    RunCredentials,
    save_credentials,
    write_private,
)
from dqpid.errors import ConfigError
from dqpid.topics import SUPERVISOR_KIND

# The supervisor's own Zenoh user (where the router lets only it start and stop the run);
# its children never see these.
SUPERVISOR_USER_ENV = "DQPID_SUPERVISOR_USER"
SUPERVISOR_PASSWORD_ENV = "DQPID_SUPERVISOR_PASSWORD"
SUPERVISOR_ONLY_ENV = frozenset({SUPERVISOR_USER_ENV, SUPERVISOR_PASSWORD_ENV})


def supervisor_credentials() -> tuple[str | None, str | None]:
    """The supervisor's own user and password ($DQPID_SUPERVISOR_USER/_PASSWORD, for a router
    started with --supervisor-user), else the services' ($DQPID_ZENOH_USER/_PASSWORD)."""
    user = os.environ.get(SUPERVISOR_USER_ENV) or None
    if user is None:
        return env_credentials()
    password = os.environ.get(SUPERVISOR_PASSWORD_ENV) or None
    if password is None:
        raise ConfigError(f"${SUPERVISOR_USER_ENV} is set but ${SUPERVISOR_PASSWORD_ENV} "
                          f"is not")
    return user, password


# --- a secured run's own credentials (`dqpid run` without --insecure) -----------------------
# What a child must not inherit from `dqpid run`'s environment in a secured run: it gets its
# own role's credentials instead, and the hub, not the child, checks the others'.
INHERITED_ZENOH_ENV = frozenset({USER_ENV, PASSWORD_ENV, CREDENTIALS_FILE_ENV})


def fresh_credentials(hub: str, processes: Iterable[tuple[str, str]],
                      tls: dict[str, str] | None, token: str) -> RunCredentials:
    """A new user and password for each (kind, id) of the run, the supervisor and an observer,
    and the live view's token."""
    kinds = {"supervisor": SUPERVISOR_KIND, **{sid: kind for kind, sid in processes},
             OBSERVER: ""}
    roles = {sid: Role(user=sid, password=secrets.token_urlsafe(24), kind=kind)
             for sid, kind in kinds.items()}
    return RunCredentials(hub=hub, roles=roles, tls=tls, token=token,
                          live_token=secrets.token_urlsafe(24))


def write_run_credentials(out_dir: Path, creds: RunCredentials) -> tuple[Path, Path]:
    """credentials.json and the hub's users file in `out_dir`, both 0600; their paths."""
    path, users = out_dir / CREDENTIALS_FILE, out_dir / USERS_FILE
    save_credentials(path, creds)
    write_private(users, creds.dictionary().encode())
    return path, users


def child_secrets(creds: RunCredentials, sid: str) -> dict[str, str]:
    """The environment that gives child `sid` its own role (never its command line)."""
    role = creds.role(sid)
    return {USER_ENV: role.user, PASSWORD_ENV: role.password}
