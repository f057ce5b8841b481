"""A secured run's TLS files when its hub listens beyond loopback: a CA and the hub's
certificate, written next to credentials.json, so encryption is one copied folder.

`dqpid run` makes a fresh certificate authority for every such run and signs with it one
certificate for the hub's address (the name or IP address remote sessions connect to, which
Zenoh checks against the certificate). The CA's private key is never written: it only signs
the hub's certificate, in memory, and is gone when the run's supervisor exits. Files, in
`<out>/tls/`: `ca.pem` (what a remote session needs, named in credentials.json), `hub.pem`
and `hub.key` (the hub's, 0600). Remote sessions authenticate with their role's user and
password over the encrypted link; they show no certificate of their own.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from dqpid.bus.run_credentials import TLS_DIR, write_private

VALID_DAYS = 30  # a run's certificates outlive any run; they are made again for the next one
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain"})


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


def hub_tls_pem(host: str, run_id: str) -> tuple[bytes, bytes, bytes]:
    """A fresh CA and a certificate it signs for `host`: (CA cert, hub cert, hub key), PEM.
    The CA's key is dropped here: nothing else is ever signed with it."""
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
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder().subject_name(_name(host)).issuer_name(ca_name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(end)
            .add_extension(x509.SubjectAlternativeName([_san(host)]), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    return (ca.public_bytes(serialization.Encoding.PEM),
            cert.public_bytes(serialization.Encoding.PEM),
            key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                              serialization.NoEncryption()))


def write_hub_tls(out_dir: Path, host: str, run_id: str) -> HubTls:
    """A fresh CA and a certificate it signs for `host`, in `out_dir/tls/`."""
    folder = out_dir / TLS_DIR
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    ca, cert, key = hub_tls_pem(host, run_id)
    files = HubTls(folder / "ca.pem", folder / "hub.pem", folder / "hub.key")
    files.ca.write_bytes(ca)
    files.cert.write_bytes(cert)
    write_private(files.key, key)
    return files
