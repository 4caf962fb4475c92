"""A throw-away PKI for tests, benches and lab setups: a CA and certificates it signs (PEM files).

Needs the ``cryptography`` package (navd's ``dev`` extra).  A real fleet uses its own
PKI (docs/fleet.md shows the equivalent ``openssl`` commands); nothing made here is
ever checked in.  Keys are ECDSA P-256; certificates are valid for one day and carry
``localhost`` and ``127.0.0.1`` (plus any given names) as subject alternative names,
with both server and client use, so one file serves a router or a car under mutual TLS.
"""

from __future__ import annotations

import datetime
import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Issued:
    cert: Path  # PEM certificate
    key: Path  # PEM private key (PKCS#8, unencrypted)


@dataclass(frozen=True)
class Authority:
    name: str
    cert: Path
    key_obj: Any
    cert_obj: Any


def _write(directory: Path, name: str, key: Any, cert: Any) -> Issued:
    from cryptography.hazmat.primitives import serialization

    directory.mkdir(parents=True, exist_ok=True)
    kp, cp = directory / f"{name}.key", directory / f"{name}.pem"
    kp.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                     serialization.NoEncryption()))
    kp.chmod(0o600)
    cp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return Issued(cp, kp)


def _builder(subject: str, issuer: Any, public_key: Any) -> Any:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)
    return (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
            .issuer_name(issuer).public_key(public_key).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1)))


def make_ca(directory: str | Path, name: str = "navd-test-ca") -> Authority:
    """A self-signed CA: ``<directory>/<name>.pem`` (give it to Zenoh as ``root_ca_certificate``)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    cert = (_builder(name, subject, key.public_key())
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    issued = _write(Path(directory), name, key, cert)
    return Authority(name, issued.cert, key, cert)


def issue(ca: Authority, directory: str | Path, common_name: str, dns: tuple[str, ...] = ()) -> Issued:
    """A leaf certificate for ``common_name`` (a car id, ``router``, ``viewer``) signed by ``ca``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = ec.generate_private_key(ec.SECP256R1())
    names: list[x509.GeneralName] = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    names += [x509.DNSName(d) for d in dns]
    cert = (_builder(common_name, ca.cert_obj.subject, key.public_key())
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key_obj.public_key()), critical=False)
            .sign(ca.key_obj, hashes.SHA256()))
    return _write(Path(directory), common_name, key, cert)


def tls_listen(ca: Authority, router: Issued) -> dict[str, Any]:
    """``transport/link/tls`` of a router demanding client certificates (mutual TLS)."""
    return {"root_ca_certificate": str(ca.cert), "listen_certificate": str(router.cert),
            "listen_private_key": str(router.key), "enable_mtls": True}


def tls_connect(ca: Authority | Path, me: Issued) -> dict[str, Any]:
    """``transport/link/tls`` of a car or viewer: trust ``ca``, present ``me``."""
    ca_path = ca.cert if isinstance(ca, Authority) else ca
    return {"root_ca_certificate": str(ca_path), "connect_certificate": str(me.cert),
            "connect_private_key": str(me.key), "enable_mtls": True}
