"""Zenoh sessions: config (endpoints, credentials, TLS), opening one, its error text, local
ports."""

from __future__ import annotations

import json
import os
import random
import re
import socket
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

import zenoh

from dqpid.errors import BusError

# Where services and the supervisor read Zenoh credentials when no --user/--password is given
# (a password on a command line is visible to every local user in `ps`). Zenoh's usrpwd is
# all-or-nothing per link: a session with credentials only links to listeners that check them
# (a credentials file), and such a listener refuses sessions without. So every session of a
# secured host gets all three.
USER_ENV = "DQPID_ZENOH_USER"
PASSWORD_ENV = "DQPID_ZENOH_PASSWORD"
CREDENTIALS_FILE_ENV = "DQPID_ZENOH_CREDENTIALS_FILE"


# TLS for `tls/` endpoints, read the same way (a supervisor's children inherit them).
TLS_CA_ENV = "DQPID_TLS_CA"
TLS_CERT_ENV = "DQPID_TLS_CERT"
TLS_KEY_ENV = "DQPID_TLS_KEY"
TLS_MUTUAL_ENV = "DQPID_TLS_MUTUAL"


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for Zenoh's `tls/` links (plain `tcp/` links ignore them).

    `ca` verifies the other side's certificate (and its name: a connect endpoint must name a
    host or address the certificate lists). `cert` and `key` are this session's own: a `tls/`
    listener needs them. With `mutual` both sides show a certificate: a listener refuses a
    session without one signed by `ca`, and a connecting session shows its own.
    """

    ca: str | None = None
    cert: str | None = None
    key: str | None = None
    mutual: bool = False

    def check(self) -> None:
        """BusError naming the first file that cannot be read or the setting that is missing."""
        if (self.cert is None) != (self.key is None):
            raise BusError("TLS: give both a certificate and its private key, or neither")
        if self.mutual and (self.ca is None or self.cert is None):
            raise BusError("mutual TLS needs a CA to check the other side and this side's "
                           "certificate and key")
        for what, path in (("CA certificate", self.ca), ("certificate", self.cert),
                           ("private key", self.key)):
            if path is not None and not (os.path.isfile(path) and os.access(path, os.R_OK)):
                raise BusError(f"TLS {what} {path}: not a readable file")

    def settings(self) -> dict[str, Any]:
        """Zenoh's `transport/link/tls` keys for these files."""
        out: dict[str, Any] = {}
        if self.ca is not None:
            out["root_ca_certificate"] = self.ca
        if self.cert is not None and self.key is not None:
            out.update(listen_certificate=self.cert, listen_private_key=self.key)
            if self.mutual:
                out.update(connect_certificate=self.cert, connect_private_key=self.key)
        if self.mutual:
            out["enable_mtls"] = True
        return out


_FLAGS = {"": False, "0": False, "false": False, "no": False, "1": True, "true": True,
          "yes": True}


def env_tls() -> TlsFiles | None:
    """TlsFiles from $DQPID_TLS_CA / _CERT / _KEY / _MUTUAL (None when none is set)."""
    ca, cert, key = (os.environ.get(k) or None for k in (TLS_CA_ENV, TLS_CERT_ENV, TLS_KEY_ENV))
    flag = os.environ.get(TLS_MUTUAL_ENV, "").strip().lower()
    if flag not in _FLAGS:
        raise BusError(f"${TLS_MUTUAL_ENV} must be one of {sorted(set(_FLAGS) - {''})}, "
                       f"got {flag!r}")
    mutual = _FLAGS[flag]
    if ca is None and cert is None and key is None and not mutual:
        return None
    return TlsFiles(ca, cert, key, mutual)


def env_credentials() -> tuple[str | None, str | None]:
    """(user, password) from $DQPID_ZENOH_USER / $DQPID_ZENOH_PASSWORD (None when unset)."""
    return os.environ.get(USER_ENV) or None, os.environ.get(PASSWORD_ENV) or None


def env_credentials_file() -> str | None:
    """$DQPID_ZENOH_CREDENTIALS_FILE: the usrpwd dictionary a listening session checks."""
    return os.environ.get(CREDENTIALS_FILE_ENV) or None


def zenoh_config(
    mode: Literal["peer", "client", "router"] = "peer",
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    *,
    multicast_scouting: bool = False,
    user: str | None = None,
    password: str | None = None,
    credentials_file: str | None = None,
    access_control: Mapping[str, Any] | str | None = None,
    tls: TlsFiles | None = None,
) -> zenoh.Config:
    """A Zenoh config with explicit endpoints (e.g. "tcp/127.0.0.1:7447", "tls/host:7447").

    user/password authenticate this session to its peers (usrpwd); a listening side checks
    incoming peers against `credentials_file` (lines "user:password") and refuses every
    session without valid credentials. `access_control` is Zenoh's `access_control` block (a
    mapping, e.g. from `access_control_rules`, or JSON5 text): on a router it filters what the
    sessions that reach the run through it may publish, subscribe and query. `tls` holds the
    certificates of `tls/` endpoints (encrypted links; see TlsFiles).
    """
    if (user is None) != (password is None):
        raise BusError("zenoh_config: give both user and password, or neither")
    listen, connect = list(listen), list(connect)
    if tls is not None:
        tls.check()
    if any(e.startswith("tls/") for e in listen) and (tls is None or tls.cert is None):
        raise BusError("a tls/ listener needs a certificate and its private key "
                       "(--tls-cert/--tls-key or $DQPID_TLS_CERT/$DQPID_TLS_KEY)")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    for key, endpoints in (("listen/endpoints", listen), ("connect/endpoints", connect)):
        try:
            cfg.insert_json5(key, json.dumps(endpoints))
        except zenoh.ZError as exc:  # Zenoh parses every endpoint here
            raise BusError(f"not a Zenoh endpoint among {endpoints} (expected "
                           f"<protocol>/<address>, e.g. tcp/127.0.0.1:7447)") from exc
    cfg.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    if credentials_file is not None:
        cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(credentials_file))
    for key, value in (tls.settings() if tls is not None else {}).items():
        cfg.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    if access_control is not None:
        text = access_control if isinstance(access_control, str) else json.dumps(access_control)
        try:
            cfg.insert_json5("access_control", text)
        except zenoh.ZError as exc:  # Zenoh checks every key and value of the block here
            raise BusError(f"invalid access_control block: {exc}") from exc
    return cfg


@contextmanager
def open_session(cfg: zenoh.Config) -> Iterator[zenoh.Session]:
    """Open a session that is closed on every exit path (a failure to open is a BusError)."""
    opened = False
    try:
        with zenoh.open(cfg) as session:
            opened = True
            yield session
    except zenoh.ZError as exc:
        if opened:
            raise
        raise BusError(f"cannot open Zenoh session: {zenoh_message(exc)}") from exc


def zenoh_message(exc: Exception) -> str:
    """Zenoh's error text without the Rust source location, with a hint where one helps."""
    text = re.sub(r"\s*\bat /\S+\.rs:\d+(:\d+)?\.?", "", str(exc).strip())
    if "Unable to connect" in text:
        # Zenoh says the same when the router refuses the login: name both causes.
        text += (" (is a Zenoh router or peer listening there, and reachable from here? A "
                 "router must be up before the sessions that connect to it. It also refuses "
                 "stale credentials: every run makes fresh ones, copy this run's file; over "
                 "tls/ the CA must be this run's tls/ca.pem)")
    return text


_PORT_RANGE_FILE = "/proc/sys/net/ipv4/ip_local_port_range"
_LISTEN_PORTS = 12_000  # how many ports outside the ephemeral range free_tcp_port picks from


def _ephemeral_range() -> tuple[int, int]:
    """The ports the kernel hands out to outgoing connections and bind(0), low and high."""
    try:
        with open(_PORT_RANGE_FILE, encoding="ascii") as f:
            low, high = (int(v) for v in f.read().split()[:2])
        return low, high
    except (OSError, ValueError):
        return 32768, 60999  # Linux's default


def _listen_ports() -> range | None:
    """Where free_tcp_port draws: below the ephemeral range, else above it (None: no room)."""
    low, high = _ephemeral_range()
    if low - _LISTEN_PORTS >= 1024:
        return range(low - _LISTEN_PORTS, low)
    if high + _LISTEN_PORTS <= 65535:
        return range(high + 1, high + 1 + _LISTEN_PORTS)
    return None


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for tests and local runs).

    Picked at random outside the ephemeral range: a port from bind(0) comes from the range every
    outgoing connection draws from, and one of those took it before the service that was to
    listen there could (seen as "Address already in use" in a busy test run).
    """
    ports = _listen_ports()
    draw = random.Random(os.urandom(8))
    for _ in range(100 if ports is not None else 0):
        assert ports is not None
        port = draw.choice(ports)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # no room or all taken
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback(port: int) -> str:
    """The loopback TCP endpoint for `port`."""
    return f"tcp/127.0.0.1:{port}"


