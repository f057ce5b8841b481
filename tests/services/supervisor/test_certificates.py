"""A run's TLS files beyond loopback: a CA, the hub's certificate for its address, private key."""

from __future__ import annotations

import ipaddress
import stat
from pathlib import Path

from cryptography import x509

from dqpid.services.supervisor.certificates import endpoint_host, is_loopback, write_hub_tls


def test_loopback_addresses_are_told_from_the_others() -> None:
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.3.2.1", "localhost", "[::1]"))
    assert not any(is_loopback(h) for h in ("10.0.0.1", "192.0.2.2", "lab-a.example", "::2"))
    assert endpoint_host("tcp/10.0.0.1:7447") == ("tcp", "10.0.0.1", "7447")
    assert endpoint_host("tls/[fd00::2]:7447") == ("tls", "[fd00::2]", "7447")


def test_the_hubs_certificate_names_its_address_and_is_signed_by_the_ca(tmp_path: Path) -> None:
    files = write_hub_tls(tmp_path, "192.0.2.2", "r1")
    ca = x509.load_pem_x509_certificate(files.ca.read_bytes())
    hub = x509.load_pem_x509_certificate(files.cert.read_bytes())
    hub.verify_directly_issued_by(ca)
    names = hub.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("192.0.2.2")]
    assert stat.S_IMODE(files.key.stat().st_mode) == 0o600
    assert sorted(p.name for p in files.ca.parent.iterdir()) == ["ca.pem", "hub.key", "hub.pem"]
