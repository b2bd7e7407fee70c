"""Test certificates for the TLS tests, made with the ``openssl`` command line (no Python deps).

:func:`make_certs` writes into a directory, as ``<name>.pem`` / ``<name>.key`` (EC P-256, valid two
days): two CAs (``ca``, ``otherca``) and leaf certificates whose common name is the file name,
each with subjectAltName ``DNS:localhost, IP:127.0.0.1`` and both server and client use.
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

OPENSSL = shutil.which("openssl")
DAYS = "2"


def _run(*args: str, cwd: Path) -> None:
    subprocess.run([OPENSSL, *args], cwd=str(cwd), check=True, capture_output=True, timeout=60)


def make_ca(d: Path, name: str) -> None:
    _run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
         "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", DAYS, "-subj", f"/CN={name}",
         "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=d)


def make_leaf(d: Path, name: str, ca: str) -> None:
    (d / f"{name}.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                                   "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    _run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key",
         "-out", f"{name}.csr", "-subj", f"/CN={name}", cwd=d)
    _run("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
         "-out", f"{name}.pem", "-days", DAYS, "-extfile", f"{name}.ext", cwd=d)


def make_certs(d: Path, leaves: dict[str, str]) -> Path:
    """CAs ``ca`` and ``otherca`` plus ``{leaf name: its CA}`` in ``d``; returns ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    for ca in ("ca", "otherca"):
        make_ca(d, ca)
    for name, ca in leaves.items():
        make_leaf(d, name, ca)
    return d
