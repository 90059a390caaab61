"""Certificates and credentials of the shore link, made with the ``cryptography`` package.

A private CA signs the router's TLS server certificate; shore tools trust only that CA. Keys are
EC P-256 (PKCS#8 PEM, what rustls in Zenoh reads). Passwords come from ``secrets``. Pure apart
from the file writes in ``write_secret``.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

CA_DAYS = 3650  # the CA outlives server certificates; re-issue servers with the same CA
SERVER_DAYS = 825  # the longest lifetime common TLS clients accept for a server certificate
EXPIRY_WARNING_DAYS = 30  # the gateway warns this long before its certificate expires


@dataclass(frozen=True)
class KeyPair:
    key_pem: bytes
    cert_pem: bytes


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "usv-ng"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def make_ca(cn: str = "usv-ng shore CA", now: dt.datetime | None = None) -> KeyPair:
    now = now or dt.datetime.now(dt.UTC)
    key = _key()
    cert = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(_name(cn))
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=CA_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    return KeyPair(_key_pem(key), cert.public_bytes(serialization.Encoding.PEM))


def _san(names: list[str]) -> x509.SubjectAlternativeName:
    out: list[x509.GeneralName] = []
    for n in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return x509.SubjectAlternativeName(out)


def make_server(ca: KeyPair, names: list[str], now: dt.datetime | None = None) -> KeyPair:
    """A TLS server certificate for ``names`` (DNS names or IP addresses), signed by ``ca``.

    The first name is the common name (what an ACL's ``cert_common_names`` would match)."""
    if not names:
        raise ValueError("a server certificate needs at least one host name or address")
    now = now or dt.datetime.now(dt.UTC)
    ca_key = serialization.load_pem_private_key(ca.key_pem, password=None)
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    key = _key()
    cert = (x509.CertificateBuilder().subject_name(_name(names[0]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=SERVER_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_san(names), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_cert.public_key()), critical=False)  # type: ignore[arg-type]
            .sign(ca_key, hashes.SHA256()))  # type: ignore[arg-type]
    return KeyPair(_key_pem(key), cert.public_bytes(serialization.Encoding.PEM))


def validity_problem(cert_pem: bytes, now: dt.datetime | None = None,
                     warn_days: int = EXPIRY_WARNING_DAYS) -> str | None:
    """Why a certificate is not one to serve with: ``ValueError`` when it has expired or is not
    valid yet (clients refuse it during the handshake, so nobody could connect); a warning
    text when it expires within ``warn_days``; None when it is fine."""
    try:
        cert = x509.load_pem_x509_certificate(cert_pem)
    except ValueError:
        raise ValueError("not a PEM certificate") from None
    now = now or dt.datetime.now(dt.UTC)
    start, end = cert.not_valid_before_utc, cert.not_valid_after_utc
    if now < start:
        raise ValueError(f"not valid before {start:%Y-%m-%d %H:%M} UTC (a clock behind?)")
    if now > end:
        raise ValueError(f"expired on {end:%Y-%m-%d %H:%M} UTC: issue a new one "
                         f"(usv shore-keys)")
    if end - now < dt.timedelta(days=warn_days):
        return f"expires on {end:%Y-%m-%d %H:%M} UTC, in {(end - now).days} days"
    return None


def new_password() -> str:
    """A random password: 32 URL-safe characters (192 bits), no ':' (the dictionary separator)."""
    return secrets.token_urlsafe(24)


def dictionary_text(credentials: dict[str, str]) -> str:
    """Zenoh's usrpwd dictionary file: one ``user:password`` a line."""
    for user, pw in credentials.items():
        if not user or ":" in user or "\n" in user + pw:
            raise ValueError(f"user name {user!r} cannot go in a Zenoh dictionary file")
    return "".join(f"{u}:{p}\n" for u, p in credentials.items())


def write_secret(path: Path, data: bytes | str) -> None:
    """Write a file readable by its owner only (0600): a new file beside ``path``, created 0600
    (``O_EXCL | O_NOFOLLOW``), then renamed over it. Opening ``path`` itself wrote the secret
    into an existing file while it was still, say, 0644 (``--force``), or through a symlink."""
    raw = data.encode() if isinstance(data, str) else data
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    try:
        os.fchmod(fd, 0o600)  # exactly: a umask only clears bits, but may clear the owner's
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
