"""``swarm certs``: a private CA and one certificate per process of a secure swarm.

The layout is the one :mod:`transport.security` reads (``DIR/ca.pem``,
``DIR/ca.key``, ``DIR/<name>.pem``, ``DIR/<name>.key``). Keys are ECDSA P-256,
written with mode 0600; every leaf certificate is valid for both TLS server and
client authentication (a peer both listens and connects) with subject
alternative names ``localhost`` and ``127.0.0.1`` plus any extra hosts given.
An existing CA in DIR is reused, so more robots can be added later.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from transport import keys
from transport.security import ROLES, SecurityError, ca_path, cert_path, key_path

__all__ = ["CertError", "Issued", "generate", "parse_ids"]

DEFAULT_HOSTS = ("localhost", "127.0.0.1")
_CA_NAME = "swarm CA"


class CertError(SecurityError):
    """Certificates that cannot be generated (bad ids, unwritable directory, damaged CA)."""


@dataclass(frozen=True)
class Issued:
    ca: Path
    ca_created: bool
    certificates: dict[str, Path]  # identity -> certificate written now
    kept: tuple[str, ...] = ()  # identities whose existing certificate was left alone


def parse_ids(text: str) -> list[str]:
    """``"r1,r2,r3"`` as a list of robot ids; raises CertError naming each bad one."""
    return _check_ids([part.strip() for part in text.split(",") if part.strip()])


def _check_ids(ids: list[str]) -> list[str]:
    problems = []
    if not ids:
        problems.append("--robots: no robot ids given (expected e.g. r1,r2,r3)")
    for rid in ids:
        if not keys.valid_name(rid):
            problems.append(f"--robots: {rid!r} must be 1-64 letters, digits, '-' or '_'")
        elif rid in ROLES or rid == "ca":
            problems.append(f"--robots: {rid!r} is reserved (the roles are {', '.join(ROLES)}; 'ca' is the CA)")
    dupes = sorted({rid for rid in ids if ids.count(rid) > 1})
    if dupes:
        problems.append(f"--robots: repeated: {', '.join(dupes)}")
    if problems:
        raise CertError("\n".join(problems))
    return ids


def _hosts(extra: Sequence[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for host in dict.fromkeys([*DEFAULT_HOSTS, *extra]):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def _write(path: Path, data: bytes, *, private: bool) -> None:
    try:
        mode = 0o600 if private else 0o644
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
        os.fchmod(fd, mode)  # also when the file was there already (--force), whatever the umask
        with os.fdopen(fd, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise CertError(f"cannot write {path}: {exc.strerror or exc}") from exc


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())


def _load_ca(cert_dir: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey] | None:
    pem, key = ca_path(cert_dir), key_path(cert_dir, "ca")
    if not pem.exists() and not key.exists():
        return None
    try:
        cert = x509.load_pem_x509_certificate(pem.read_bytes())
        private = serialization.load_pem_private_key(key.read_bytes(), password=None)
    except (OSError, ValueError) as exc:
        raise CertError(f"{cert_dir}: an existing CA (ca.pem, ca.key) cannot be loaded: {exc}") from exc
    if not isinstance(private, ec.EllipticCurvePrivateKey) or private.public_key() != cert.public_key():
        raise CertError(f"{cert_dir}: ca.key does not belong to ca.pem")
    return cert, private


def _new_ca(now: dt.datetime, days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, _CA_NAME)])
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(hours=1))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                key_encipherment=False, data_encipherment=False, key_agreement=False, encipher_only=False, decipher_only=False,
            ),
            critical=True,
        )  # fmt: skip
        .add_extension(ski, critical=False)
        .sign(key, hashes.SHA256())
    )
    return cert, key


def _expiry(cert: x509.Certificate) -> dt.datetime:
    utc = getattr(cert, "not_valid_after_utc", None)  # cryptography >= 42; the naive one is deprecated there
    return utc if utc is not None else cert.not_valid_after.replace(tzinfo=dt.timezone.utc)


def _leaf(name: str, ca: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey, hosts: list[x509.GeneralName], now: dt.datetime, days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(hours=1))
        .not_valid_after(min(now + dt.timedelta(days=days), _expiry(ca)))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True, key_cert_sign=False, crl_sign=False, content_commitment=False,
                key_encipherment=False, data_encipherment=False, key_agreement=False, encipher_only=False, decipher_only=False,
            ),
            critical=True,
        )  # fmt: skip
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        .add_extension(x509.SubjectAlternativeName(hosts), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    return cert, key


def generate(cert_dir: Path, robots: Sequence[str], *, hosts: Sequence[str] = (), days: int = 365, force: bool = False) -> Issued:
    """Write (or reuse) the CA and a certificate and key for every role and robot in ``cert_dir``.

    robots: robot ids (CN of each robot's certificate). hosts: extra subject
    alternative names (DNS names or IP addresses) for multi-host set-ups.
    An existing certificate is kept unless ``force``; then it is reissued
    (with a new key). So ``swarm certs DIR --robots r5`` adds a robot.
    """
    ids = _check_ids(list(robots))
    if not 1 <= days <= 36500:
        raise CertError(f"--days must be between 1 and 36500 (100 years), got {days}")
    for host in hosts:
        if not host or not host.isascii() or any(c.isspace() or c in "/\\" for c in host):
            raise CertError(f"--host {host!r}: expected an ASCII DNS name or IP address")
    cert_dir = Path(cert_dir)
    try:
        cert_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CertError(f"cannot create {cert_dir}: {exc.strerror or exc}") from exc
    if not cert_dir.is_dir() or not os.access(cert_dir, os.W_OK | os.X_OK):
        raise CertError(f"{cert_dir}: not a writable directory")
    names = [*ROLES, *ids]
    kept = () if force else tuple(n for n in names if cert_path(cert_dir, n).exists() and key_path(cert_dir, n).exists())
    now = dt.datetime.now(dt.timezone.utc)
    loaded = _load_ca(cert_dir)
    created = loaded is None
    ca, ca_key = loaded or _new_ca(now, days)
    if created:
        _write(key_path(cert_dir, "ca"), _key_pem(ca_key), private=True)
        _write(ca_path(cert_dir), ca.public_bytes(serialization.Encoding.PEM), private=False)
    san = _hosts(hosts)
    issued: dict[str, Path] = {}
    for name in names:
        if name in kept:
            continue
        cert, key = _leaf(name, ca, ca_key, san, now, days)
        _write(key_path(cert_dir, name), _key_pem(key), private=True)
        _write(cert_path(cert_dir, name), cert.public_bytes(serialization.Encoding.PEM), private=False)
        issued[name] = cert_path(cert_dir, name)
    # Keys kept from an earlier run (the CA's among them) are made owner-only too; _write did the new ones.
    for name in ([] if created else ["ca"]) + list(kept):
        kp = key_path(cert_dir, name)
        try:
            if kp.exists() and kp.stat().st_mode & 0o077:
                kp.chmod(0o600)
        except OSError as exc:
            raise CertError(f"cannot make {kp} owner-only: {exc.strerror or exc}") from exc
    return Issued(ca_path(cert_dir), created, issued, kept)
