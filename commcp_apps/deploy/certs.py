"""``commcp deploy certs``: a private CA and one certificate per process identity, made with
the ``openssl`` command (no Python crypto package needed), and one Zenoh configuration file
per identity that presents it (mutual TLS).

Identities: ``router``, ``sim``, ``worker`` and the robots ``r0`` … ``r{N-1}``; each
certificate's common name is its identity, which the router's access control
(:mod:`commcp_apps.deploy.acl`) names. Every certificate carries the subjectAltNames
``DNS:<identity>``, ``DNS:localhost``, ``IP:127.0.0.1`` and the router's ``--router-host``
names, so a client can check the router's name whatever address it is reached at.

Files in ``DIR``: ``ca.pem`` (``ca.key`` stays with whoever signs), ``<id>.pem`` /
``<id>.key`` (mode 0600), ``<id>.json5`` (that process' ``--zenoh-config``) and
``router.json5`` (``commcp router --config``: TLS listen, mutual TLS, the access control).
Paths inside the configurations are relative to the directory: ``commcp`` resolves them
against the file's own directory (:data:`commcp_runtime.config.bus.CONFIG_FILE_KEYS`), so
copy the directory anywhere, but give the files to ``commcp`` commands, not to other Zenoh
programs (which resolve them against their working directory).
"""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

from commcp_apps.deploy.acl import SERVICES, access_control
from commcp_runtime.errors import CommCPError
from commcp_runtime.files import write_atomic
from commcp_runtime.keys import check_chunk

DAYS = 365


def identities(robots: int) -> list[str]:
    if not 1 <= robots <= 64:
        raise CommCPError(f"--robots: between 1 and 64, got {robots}")
    return [*SERVICES, *(f"r{i}" for i in range(robots))]


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CommCPError("commcp deploy certs needs the openssl command (apt-get install openssl)")
    done = subprocess.run([exe, *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise CommCPError(f"openssl {args[0]} failed: {' '.join(done.stderr.split())[:300]}")


def _san(name: str, hosts: list[str]) -> str:
    names = [name, "localhost", "127.0.0.1", *hosts]
    out: list[str] = []
    for n in dict.fromkeys(names):
        try:
            ipaddress.ip_address(n)
            out.append(f"IP:{n}")
        except ValueError:
            out.append(f"DNS:{n}")
    return ",".join(out)


# A new P-256 key, not encrypted (the files are mode 0600): what each ``openssl req`` makes.
NEW_KEY = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")


def make_ca(out: Path, days: int) -> None:
    _openssl(
        "req",
        "-x509",
        *NEW_KEY,
        "-keyout",
        str(out / "ca.key"),
        "-out",
        str(out / "ca.pem"),
        "-days",
        str(days),
        "-subj",
        "/CN=commcp-ca",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
    )
    os.chmod(out / "ca.key", 0o600)


def make_cert(out: Path, name: str, hosts: list[str], days: int) -> None:
    """``name``'s key and certificate, signed by the CA in ``out``."""
    check_chunk(name, "identity")
    key, csr, ext = out / f"{name}.key", out / f"{name}.csr", out / f"{name}.ext"
    _openssl("req", *NEW_KEY, "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={name}")
    ext.write_text(
        f"subjectAltName={_san(name, hosts)}\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    _sign(out, csr, ext, out / f"{name}.pem", days)
    os.chmod(key, 0o600)
    csr.unlink()
    ext.unlink()


def _sign(out: Path, csr: Path, ext: Path, pem: Path, days: int) -> None:
    """The certificate ``pem`` for the request ``csr`` with the extensions ``ext``, signed by
    the CA in ``out``."""
    ca = ("-CA", str(out / "ca.pem"), "-CAkey", str(out / "ca.key"), "-CAcreateserial")
    _openssl("x509", "-req", "-in", str(csr), *ca, "-out", str(pem), "-days", str(days), "-extfile", str(ext))


def client_config(name: str) -> dict[str, Any]:
    """A process' Zenoh configuration: mutual TLS with its own certificate (paths relative
    to the configuration file, so the directory can be copied anywhere)."""
    d = Path()
    return {
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(d / "ca.pem"),
                    "enable_mtls": True,
                    "connect_private_key": str(d / f"{name}.key"),
                    "connect_certificate": str(d / f"{name}.pem"),
                    "verify_name_on_connect": True,
                }
            }
        }
    }


def router_config(robots: list[str], listen: list[str], run: str = "*") -> dict[str, Any]:
    """The router's Zenoh configuration: TLS listen, mutual TLS required, the access control."""
    d = Path()
    return {
        "mode": "router",
        "listen": {"endpoints": listen},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(d / "ca.pem"),
                    "enable_mtls": True,
                    "listen_private_key": str(d / "router.key"),
                    "listen_certificate": str(d / "router.pem"),
                }
            }
        },
        "access_control": access_control(robots, run),
    }


def write_json5(path: Path, data: dict[str, Any], what: str) -> None:
    write_atomic(path, f"// {what}, written by commcp deploy\n{json.dumps(data, indent=2)}\n")


def make_all(
    out: Path, robots: int, hosts: list[str], listen: list[str], days: int = DAYS, run: str = "*"
) -> list[str]:
    """The CA, every identity's certificate and Zenoh configuration; returns the identities."""
    names = identities(robots)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "ca.key").exists():
        make_ca(out, days)
    for name in names:
        make_cert(out, name, hosts, days)
        if name != "router":
            write_json5(out / f"{name}.json5", client_config(name), f"Zenoh configuration of {name}")
    rids = [n for n in names if n not in SERVICES]
    write_json5(out / "router.json5", router_config(rids, listen, run), "the site router's configuration")
    return names
