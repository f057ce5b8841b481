"""A run's credentials file, `<out>/credentials.json`: what a process needs to join the run.

`dqpid run` writes it (mode 0600) for every run it secures; a learner or plant on another
machine gets a copy and joins with `dqpid service ... --credentials credentials.json`:

    {"hub": "<zenoh endpoint>",
     "roles": {"<service id, e.g. plant0>": {"user": "...", "password": "..."}, ...},
     "tls": null or {"root_ca_certificate": "<path>", ...},
     "token": "<hex>",
     "live_token": "<url-safe text>"}

`roles` holds one entry per process of the run (the supervisor, each service by its id; each
also names its service `kind`, which a hub started apart reads to build its rules) and
"observer" (may subscribe to everything, publish nothing: for viewers and tests). `tls` holds
Zenoh's `transport/link/tls` settings of the hub's certificate authority (paths next to the
file) or null; `token` is the run's seal secret (`dqpid.bus.seal`); `live_token` is what a
viewer of the live view beyond loopback puts in its URL (`wss://HOST:PORT/?token=...`), a
secret of its own, so that a URL kept in a browser's history gives away nothing else. Whoever
holds the file can act as any role of the run: copy it only to machines that run the run's
services. For each
process started elsewhere (a remote learner) `dqpid run` also writes `credentials-<id>.json`,
the same with that role only: the file to copy to its machine.
"""

from __future__ import annotations

import os
from pathlib import Path

import msgspec

from dqpid.bus.seal import Seal
from dqpid.errors import BusError

CREDENTIALS_FILE = "credentials.json"
USERS_FILE = "zenoh-users.txt"  # the hub's usrpwd dictionary, next to credentials.json
TLS_DIR = "tls"  # the run's CA and the hub's certificate, next to credentials.json
OBSERVER = "observer"  # the role that may watch the run and publish nothing
# The live view's token, given by `dqpid run` to its live service (never on a command line).
LIVE_TOKEN_ENV = "DQPID_LIVE_TOKEN"


class Role(msgspec.Struct, frozen=True, forbid_unknown_fields=True, omit_defaults=True):
    user: str
    password: str
    kind: str = ""  # the service kind the role acts as ("" for the observer), for a hub's rules


class RunCredentials(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    hub: str  # the endpoint every session of the run connects to
    roles: dict[str, Role]
    tls: dict[str, str] | None = None  # Zenoh transport/link/tls settings (paths), or null
    token: str = ""  # the run's seal secret (hex)
    live_token: str = ""  # the live view's URL token beyond loopback ("" : none)

    def role(self, name: str) -> Role:
        try:
            return self.roles[name]
        except KeyError:
            raise BusError(f"the credentials file has no role {name!r} (it has "
                           f"{', '.join(sorted(self.roles))})") from None

    def seal(self) -> Seal | None:
        return Seal.from_hex(self.token, "the credentials file's token") if self.token else None

    def dictionary(self) -> str:
        """Zenoh's usrpwd dictionary: one "user:password" line per role."""
        return "".join(f"{r.user}:{r.password}\n" for r in self.roles.values())


def role_file(role: str) -> str:
    """The name of a run's credentials file that holds only `role` (credentials-agent0.json)."""
    return f"credentials-{role}.json"


def write_private(path: Path, data: bytes) -> None:
    """Write `data` to a file only its owner may read (0600 from its creation on)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)  # an older file of that name may have had looser bits
        os.write(fd, data)
    finally:
        os.close(fd)


def save_credentials(path: Path, creds: RunCredentials) -> None:
    write_private(path, msgspec.json.format(msgspec.json.encode(creds), indent=2) + b"\n")


def load_credentials(path: Path) -> RunCredentials:
    """The credentials file at `path`; BusError naming what is wrong with it."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BusError(f"credentials file {path}: cannot read: {exc.strerror}") from None
    try:
        return msgspec.json.decode(data, type=RunCredentials)
    except msgspec.ValidationError as exc:
        raise BusError(f"credentials file {path}: {exc}") from None
    except msgspec.DecodeError as exc:
        raise BusError(f"credentials file {path}: not JSON ({exc})") from None
