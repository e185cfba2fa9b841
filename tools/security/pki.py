"""A development certificate authority and one certificate per identity, with the ``cryptography`` library.

Every certificate carries its identity as its subject's common name (what the router's ACL matches), is signed
by the CA with ECDSA P-256 / SHA-256, and is good for client and server authentication. Private keys are written
0600 in a folder made 0700. A site with its own PKI passes its CA's certificate and key instead, or issues the
certificates itself with the same common names (the layout is in ``services.common.tls``).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from services.common.tls import CA_CERT, ROUTER, cert_path, key_path

CA_KEY = "ca.key"
ROUTER_NAMES = ("localhost", "127.0.0.1", "::1", "router", "zenoh")
"""Names the router's certificate is good for by default (loopback, and the compose service names)."""


@dataclass(frozen=True)
class Authority:
    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @property
    def name(self) -> x509.Name:
        return self.cert.subject


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def write_private(path: Path, data: bytes) -> None:
    """``data`` into ``path``, readable by its owner only (its folder made 0700 if new)."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(data)
    os.chmod(path, 0o600)  # an existing file keeps its mode through O_CREAT


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    pkcs8 = serialization.PrivateFormat.PKCS8
    write_private(path, key.private_bytes(serialization.Encoding.PEM, pkcs8, serialization.NoEncryption()))


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def new_authority(folder: Path, name: str = "forkfleet development CA", days: int = 3650) -> Authority:
    """A new self-signed CA, written to ``folder/ca.pem`` and ``folder/ca.key``."""
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    _write_key(folder / CA_KEY, key)
    _write_cert(folder / CA_CERT, cert)
    return Authority(key, cert)


def load_authority(cert_file: Path, key_file: Path) -> Authority:
    """A CA from its PEM certificate and (unencrypted) PEM key; ``ValueError`` if they do not belong together."""
    cert = x509.load_pem_x509_certificate(cert_file.read_bytes())
    key = serialization.load_pem_private_key(key_file.read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{key_file}: an EC private key is needed (got {type(key).__name__})")
    ours = key.public_key().public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    theirs = cert.public_key().public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    if ours != theirs:
        raise ValueError(f"{key_file} is not the key of {cert_file}")
    return Authority(key, cert)


def _alt_names(names: tuple[str, ...]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for name in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(name)))
        except ValueError:
            out.append(x509.DNSName(name))
    return out


def issue(
    ca: Authority,
    common_name: str,
    folder: Path,
    file_name: str | None = None,
    days: int = 365,
    hosts: tuple[str, ...] = (),
    not_before: dt.datetime | None = None,
) -> Path:
    """A certificate for ``common_name`` signed by ``ca``, written with its key under ``folder`` (as
    ``<file_name or common_name>.pem`` / ``.key``); ``hosts``: the names a listener is reached by. Returns the
    certificate's path."""
    key = ec.generate_private_key(ec.SECP256R1())
    start = not_before or _now() - dt.timedelta(minutes=5)
    builder = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
        .issuer_name(ca.name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH, ExtendedKeyUsageOID.SERVER_AUTH]), critical=False
        )
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()), critical=False)
    )
    if hosts:
        builder = builder.add_extension(x509.SubjectAlternativeName(_alt_names(hosts)), critical=False)
    cert = builder.sign(ca.key, hashes.SHA256())
    name = file_name or common_name
    _write_key(key_path(folder, name), key)
    _write_cert(cert_path(folder, name), cert)
    return cert_path(folder, name)


def router_hosts(extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The names the router's certificate is good for: the defaults and ``extra``, each once."""
    return tuple(dict.fromkeys((*ROUTER_NAMES, *extra)))


def identity_hosts(identity: str, extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The names an identity's certificate is good for: a router's (the fleet's, or a truck's, which listens on
    its truck's loopback too) the router names and ``extra``; anyone else's none."""
    return router_hosts(extra) if identity == ROUTER or identity.startswith(f"{ROUTER}/") else ()


def issue_router(ca: Authority, folder: Path, hosts: tuple[str, ...] = ROUTER_NAMES, days: int = 365) -> Path:
    return issue(ca, ROUTER, folder, days=days, hosts=hosts)


def common_name(cert_file: Path) -> str:
    cert = x509.load_pem_x509_certificate(cert_file.read_bytes())
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else ""
