"""A secured run's TLS files when its hub (or live view) listens beyond loopback: a CA and the
hub's certificate, written next to credentials.json, so encryption is one copied folder.

`dqpid run` makes a fresh certificate authority for every such run and signs with it one
certificate for the hub's address (the name or IP address remote sessions connect to, which
Zenoh checks against the certificate). The CA's private key is never written: it only signs
the hub's certificate, in memory, and is gone when the run's supervisor exits. Files, in
`<out>/tls/`: `ca.pem` (what a remote session needs, named in credentials.json), `hub.pem`
and `hub.key` (the hub's, 0600), and for a live view served beyond loopback `live.pem` and
`live.key`, signed by the same CA (the one a viewer's browser or OS must trust for wss).
Remote sessions authenticate with their role's user and password over the encrypted link;
they show no certificate of their own.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from dqpid.bus.run_credentials import TLS_DIR, write_private

VALID_DAYS = 30  # a run's certificates outlive any run; they are made again for the next one
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain"})
WILDCARDS = frozenset({"0.0.0.0", "::", ""})  # binds to every address of the machine


@dataclass(frozen=True)
class HubTls:
    ca: Path  # the CA certificate remote sessions check the hub with
    cert: Path
    key: Path


def is_loopback(host: str) -> bool:
    """Whether `host` (an endpoint's address part) stays on this machine."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def endpoint_host(endpoint: str) -> tuple[str, str, str]:
    """("tcp", "10.0.0.1", "7447") of "tcp/10.0.0.1:7447" (IPv6 in brackets)."""
    protocol, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    return protocol, host, port.split("#", 1)[0]


def _name(common: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common)])


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host.strip("[]")))
    except ValueError:
        return x509.DNSName(host)


def run_tls_pem(run_id: str, names: Mapping[str, Sequence[str]]
                ) -> tuple[bytes, dict[str, tuple[bytes, bytes]]]:
    """A fresh CA and, for each `names` entry (e.g. "hub", "live"), a certificate it signs for
    those hosts: (CA cert, {entry: (cert, key)}), PEM. The CA's key is dropped here: nothing
    else is ever signed with it."""
    now = dt.datetime.now(dt.UTC)
    start, end = now - dt.timedelta(minutes=5), now + dt.timedelta(days=VALID_DAYS)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name(f"DQPID run {run_id} CA")
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(start).not_valid_after(end)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(
              digital_signature=True, content_commitment=False, key_encipherment=False,
              data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
              encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    signed: dict[str, tuple[bytes, bytes]] = {}
    for entry, hosts in names.items():
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(_name(hosts[0])).issuer_name(ca_name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.SubjectAlternativeName([_san(h) for h in dict.fromkeys(hosts)]),
                               critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        signed[entry] = (cert.public_bytes(serialization.Encoding.PEM),
                         key.private_bytes(serialization.Encoding.PEM,
                                           serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    return ca.public_bytes(serialization.Encoding.PEM), signed


def hub_tls_pem(host: str, run_id: str) -> tuple[bytes, bytes, bytes]:
    """A fresh CA and a certificate it signs for `host`: (CA cert, hub cert, hub key), PEM."""
    ca, signed = run_tls_pem(run_id, {"hub": [host]})
    return (ca, *signed["hub"])


def write_hub_tls(out_dir: Path, host: str, run_id: str) -> HubTls:
    """A fresh CA and a certificate it signs for `host`, in `out_dir/tls/`."""
    ca, certs = write_run_tls(out_dir, run_id, {"hub": [host]})
    return HubTls(ca, *certs["hub"])


def write_run_tls(out_dir: Path, run_id: str, names: Mapping[str, Sequence[str]]
                  ) -> tuple[Path, dict[str, tuple[Path, Path]]]:
    """`run_tls_pem`'s files in `out_dir/tls/`: `ca.pem` and, per entry, `<entry>.pem` and
    `<entry>.key` (0600)."""
    folder = out_dir / TLS_DIR
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    ca, signed = run_tls_pem(run_id, names)
    ca_path = folder / "ca.pem"
    ca_path.write_bytes(ca)
    written: dict[str, tuple[Path, Path]] = {}
    for entry, (cert, key) in signed.items():
        cert_path, key_path = folder / f"{entry}.pem", folder / f"{entry}.key"
        cert_path.write_bytes(cert)
        write_private(key_path, key)
        written[entry] = (cert_path, key_path)
    return ca_path, written


def served_names(host: str) -> list[str]:
    """The names a certificate for a server bound to `host` must hold: the host itself, or
    for a wildcard bind (0.0.0.0, ::) this machine's host names and addresses, and loopback
    (a client may come through an SSH tunnel)."""
    if host not in WILDCARDS:
        return [host]
    names = [socket.gethostname(), socket.getfqdn()]
    try:
        infos = socket.getaddrinfo(names[0], None)
    except OSError:
        infos = []
    names += [str(info[4][0]) for info in infos]
    return list(dict.fromkeys([*names, "localhost", "127.0.0.1", "::1"]))
