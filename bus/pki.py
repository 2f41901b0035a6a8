"""A throwaway certificate authority for tests and a first try, made with ``openssl``.

Each certificate gets the common name of an identity (``site-a``, ``agent-3``, ...), so
mTLS access control can match it, and subject alternative names for the hosts it may be
reached at (zenoh checks that the name in ``--connect`` is among them). Keys are ECDSA
P-256, PKCS#8, written with mode 0600. For a real deployment use your organisation's CA;
this one has no revocation and its key sits next to the certificates.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from commflock.bus.errors import CommflockError

__all__ = ["CertPair", "ThrowawayPki", "openssl_available", "make_throwaway_pki"]

DEFAULT_HOSTS = ("localhost", "127.0.0.1")


@dataclass(frozen=True)
class CertPair:
    """A certificate and its private key (PEM files)."""

    cert: Path
    key: Path


@dataclass(frozen=True)
class ThrowawayPki:
    """What :func:`make_throwaway_pki` wrote.

    Attributes
    ----------
    ca : CertPair
        The CA certificate (give it to ``--tls-ca``) and its key (keep it away from robots).
    certs : dict of str to CertPair
        One certificate per identity, with that identity as its common name.
    """

    ca: CertPair
    certs: dict[str, CertPair] = field(default_factory=dict)

    def __getitem__(self, name: str) -> CertPair:
        return self.certs[name]


def openssl_available() -> bool:
    """Whether the ``openssl`` command is on the PATH."""
    return shutil.which("openssl") is not None


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CommflockError("the 'openssl' command is not installed: install it (e.g. 'apt-get install openssl') "
                             "or bring certificates made by your own CA")
    done = subprocess.run([exe, *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise CommflockError(f"openssl {args[0]} failed: {done.stderr.strip()[-400:]}")


def _san(hosts: Sequence[str]) -> str:
    parts = []
    for host in hosts:
        try:
            ipaddress.ip_address(host)
            parts.append(f"IP:{host}")
        except ValueError:
            parts.append(f"DNS:{host}")
    return ",".join(parts)


def _private(path: Path) -> None:
    os.chmod(path, 0o600)


def make_throwaway_pki(directory: str | os.PathLike[str], names: Sequence[str], *,
                       hosts: Sequence[str] = DEFAULT_HOSTS, days: int = 30,
                       ca_name: str = "commflock-test-ca") -> ThrowawayPki:
    """Write a CA and one certificate per name into ``directory``.

    Parameters
    ----------
    directory : path
        Created if missing; gets ``ca.pem``, ``ca.key``, ``<name>.pem``, ``<name>.key``.
    names : sequence of str
        Identities (common names), e.g. ``["site-a", "site-b", "agent-4"]``.
    hosts : sequence of str
        Host names and IP addresses put in every certificate's subject alternative names.
    days : int
        Validity.
    ca_name : str
        The CA's common name.

    Returns
    -------
    ThrowawayPki

    Raises
    ------
    CommflockError
        When ``openssl`` is missing or fails.
    """
    if not names:
        raise CommflockError("make_throwaway_pki: give at least one certificate name")
    if not hosts:
        raise CommflockError("make_throwaway_pki: give at least one host name or address for the certificates")
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    ca = CertPair(out / "ca.pem", out / "ca.key")
    curve = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    _openssl("req", "-x509", *curve, "-keyout", str(ca.key), "-out", str(ca.cert), "-days", str(days),
             "-subj", f"/CN={ca_name}", "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    _private(ca.key)
    pki = ThrowawayPki(ca=ca)
    with tempfile.TemporaryDirectory() as tmp:
        ext = Path(tmp) / "leaf.cnf"
        ext.write_text("basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                       f"extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName={_san(hosts)}\n")
        for name in names:
            if not name or "/" in name or name.startswith("."):
                raise CommflockError(f"make_throwaway_pki: {name!r} is not a usable certificate name")
            pair = CertPair(out / f"{name}.pem", out / f"{name}.key")
            csr = Path(tmp) / f"{name}.csr"
            _openssl("req", "-new", *curve, "-keyout", str(pair.key), "-out", str(csr), "-subj", f"/CN={name}")
            _private(pair.key)
            _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca.cert), "-CAkey", str(ca.key),
                     "-set_serial", f"0x{secrets.token_hex(8)}", "-days", str(days), "-out", str(pair.cert),
                     "-extfile", str(ext))
            pki.certs[name] = pair
    return pki
