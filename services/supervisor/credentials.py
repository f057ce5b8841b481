"""The supervisor's own Zenoh credentials, kept from its children.

Where a router lets only the supervisor start and stop a run (`dqpid service router
--supervisor-user`), the supervisor logs in with a user of its own; its children are started
without these variables (process.py), so no service can act as the supervisor.
"""

from __future__ import annotations

import os

from dqpid.bus import env_credentials
from dqpid.errors import ConfigError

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
