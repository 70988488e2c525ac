"""The cell's keys: a certificate authority and one mutual-TLS certificate per process identity.

``make_cell_keys(out)`` writes (all files 0600, each written to a temp file, fsynced and renamed)::

    ca.pem                       the cell CA's certificate (every process trusts this one CA)
    ca.key                       the CA's private key (keep it off the cell PC after making the keys)
    <identity>.pem, <identity>.key   for daemon, supervisor, twin, viewer

A certificate's common name is its identity: the Zenoh access control of the cell
(``arcloop.bus.access``) grants each common name its part. Keys are ECDSA P-256 (small and fast to
handshake); certificates carry the host names and addresses a peer dials (``sans``) so that Zenoh's
name check on connect holds. docs/reliability.md describes the threat model.
"""
from __future__ import annotations

import datetime
import ipaddress
import logging
import os
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

IDENTITIES: tuple[str, ...] = ("daemon", "supervisor", "twin", "viewer")
DEFAULT_SANS: tuple[str, ...] = ("127.0.0.1", "localhost")


class KeysError(RuntimeError):
    """The keys cannot be written (the message names the path and why)."""


@dataclass(frozen=True)
class CellKeys:
    """The files of one cell's keys (absolute paths)."""

    folder: Path

    @property
    def ca(self) -> Path:
        return self.folder / "ca.pem"

    def certificate(self, identity: str) -> Path:
        return self.folder / f"{identity}.pem"

    def private_key(self, identity: str) -> Path:
        return self.folder / f"{identity}.key"


def _write_private(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` readable by its owner only (0600), atomically."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as e:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise KeysError(f"{path}: cannot write ({e.strerror or e})") from None


def _san(names: tuple[str, ...] | list[str]) -> list:
    from cryptography import x509

    out: list = []
    for n in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return out


def make_cell_keys(out: str | Path, cell: str = "arcloop", sans: tuple[str, ...] | list[str] = DEFAULT_SANS,
                   days: int = 3650, identities: tuple[str, ...] = IDENTITIES) -> CellKeys:
    """Makes a new CA and a certificate per identity in folder ``out`` (created 0700 if missing).

    Raises KeysError when ``out`` is a file or cannot be written. Existing files are replaced.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    folder = Path(out).absolute()
    if folder.exists() and not folder.is_dir():
        raise KeysError(f"{folder}: --out is a file, expected a folder")
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as e:
        raise KeysError(f"{folder}: cannot make the folder ({e.strerror or e})") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise KeysError(f"{folder}: the folder is not writable")

    def pem_key(k: ec.EllipticCurvePrivateKey) -> bytes:
        return k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                               serialization.NoEncryption())

    now = datetime.datetime.now(datetime.timezone.utc)
    # A minute back: a peer whose clock is a little behind must not see a certificate from the future.
    not_before, not_after = now - datetime.timedelta(minutes=1), now + datetime.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "arcloop"),
                         x509.NameAttribute(NameOID.COMMON_NAME, f"arcloop cell CA {cell}")])
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(not_before).not_valid_after(not_after)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                            key_encipherment=False, data_encipherment=False, key_agreement=False,
                                            key_cert_sign=True, crl_sign=True, encipher_only=False,
                                            decipher_only=False), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
               .sign(ca_key, hashes.SHA256()))
    keys = CellKeys(folder)
    _write_private(folder / "ca.key", pem_key(ca_key))
    _write_private(keys.ca, ca_cert.public_bytes(serialization.Encoding.PEM))
    for ident in identities:
        k = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "arcloop"),
                                         x509.NameAttribute(NameOID.COMMON_NAME, ident)]))
                .issuer_name(ca_name).public_key(k.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(not_before).not_valid_after(not_after)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.SubjectAlternativeName(_san(sans)), critical=False)
                # Every process both listens and connects (a peer), so each certificate serves both ends.
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write_private(keys.private_key(ident), pem_key(k))
        _write_private(keys.certificate(ident), cert.public_bytes(serialization.Encoding.PEM))
    log.info("cell keys for %s written to %s", ", ".join(identities), folder)
    return keys
