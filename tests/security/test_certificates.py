"""Certificates that cannot serve (expired, not yet valid, signed by another CA) are refused
before the session opens, with one line naming the file; no network is used."""

from __future__ import annotations

import datetime as dt
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from commcp_apps.deploy.certs import make_all
from commcp_runtime.bus import BusConfig
from commcp_runtime.certcheck import check_dates, validity
from commcp_runtime.errors import CommCPError
from tests.deploy.netns import ROOT

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
LISTEN = ["tls/127.0.0.1:7447"]  # written into router.json5; nothing listens in these tests
CA_CONF = """[ca]
default_ca = d
[d]
database = db/index.txt
new_certs_dir = db
serial = db/serial
default_md = sha256
policy = p
unique_subject = no
[p]
commonName = supplied
"""
EXT = (
    "subjectAltName=DNS:{name},DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
    "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n"
)


def openssl(cwd: Path, *args: str) -> None:
    done = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr


def dated_cert(site: Path, name: str, start: str, end: str) -> str:
    """A key and certificate for ``name`` signed by the site's CA, valid from ``start`` to
    ``end`` (``YYYYMMDDHHMMSSZ``: ``openssl ca`` can date a certificate in the past, which
    ``-days`` cannot), and a client configuration presenting them; returns the file stem."""
    stem = f"{name}-{start[:4]}-{end[:4]}"
    db = site / "db"
    db.mkdir(exist_ok=True)
    (db / "index.txt").touch()
    if not (db / "serial").exists():
        (db / "serial").write_text("1000\n")
    (site / "ca.cnf").write_text(CA_CONF)
    (site / f"{stem}.ext").write_text(EXT.format(name=name))
    openssl(site, "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
            "-keyout", f"{stem}.key", "-out", f"{stem}.csr", "-subj", f"/CN={name}")  # fmt: skip
    openssl(site, "ca", "-batch", "-config", "ca.cnf", "-cert", "ca.pem", "-keyfile", "ca.key", "-notext",
            "-in", f"{stem}.csr", "-out", f"{stem}.pem", "-startdate", start, "-enddate", end,
            "-extfile", f"{stem}.ext")  # fmt: skip
    config = (site / f"{name}.json5").read_text()
    (site / f"{stem}.json5").write_text(
        config.replace(f'"{name}.key"', f'"{stem}.key"').replace(f'"{name}.pem"', f'"{stem}.pem"')
    )
    return stem


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    make_all(out, 1, [], LISTEN)
    return out


def client(config: Path) -> BusConfig:
    return BusConfig(mode="client", connect=("tls/127.0.0.1:1",), zenoh_config=str(config))


def refusal(config: Path) -> str:
    with pytest.raises(CommCPError) as err:
        client(config).to_zenoh()
    assert "\n" not in str(err.value) and str(config) in str(err.value)
    return str(err.value)


def test_the_site_certificates_pass(site: Path) -> None:
    for name in ("r0", "sim", "worker"):
        client(site / f"{name}.json5").to_zenoh()
    BusConfig(mode="router", listen=tuple(LISTEN), zenoh_config=str(site / "router.json5")).to_zenoh()


def test_an_expired_certificate_is_one_line_naming_it_and_its_date(site: Path) -> None:
    stem = dated_cert(site, "r0", "20200101000000Z", "20210101000000Z")
    assert validity(_der(site / f"{stem}.pem")) == (dt.datetime(2020, 1, 1, tzinfo=dt.UTC),
                                                     dt.datetime(2021, 1, 1, tzinfo=dt.UTC))  # fmt: skip
    line = refusal(site / f"{stem}.json5")
    assert f"{site / stem}.pem: certificate expired on 2021-01-01 00:00:00 UTC" in line
    assert "commcp deploy certs" in line


def test_a_certificate_not_yet_valid_is_refused(site: Path) -> None:
    stem = dated_cert(site, "sim", "20500101000000Z", "20510101000000Z")  # GeneralizedTime dates
    assert "not valid before 2050-01-01 00:00:00 UTC" in refusal(site / f"{stem}.json5")


def test_a_certificate_of_another_ca_is_refused(site: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    make_all(other, 1, [], LISTEN)  # the same names and CA name, another CA key
    for suffix in ("key", "pem"):
        shutil.copy(other / f"r0.{suffix}", site / f"foreign.{suffix}")
    config = site / "foreign.json5"
    config.write_text((site / "r0.json5").read_text().replace('"r0.', '"foreign.'))
    line = refusal(config)
    assert f"{site}/foreign.pem: certificate not signed by the run's CA {site}/ca.pem" in line


def test_the_dates_are_checked_against_now(site: Path) -> None:
    pem = site / "r0.pem"
    _, not_after = validity(_der(pem))
    check_dates(str(pem), "certificate", now=not_after)
    with pytest.raises(CommCPError, match="expired on"):
        check_dates(str(pem), "certificate", now=not_after + dt.timedelta(seconds=1))


@pytest.mark.timeout(60)
def test_the_router_with_an_expired_certificate_stops_at_start_with_one_line(site: Path) -> None:
    stem = dated_cert(site, "router", "20200101000000Z", "20210101000000Z")
    config = site / "router-expired.json5"
    config.write_text((site / "router.json5").read_text().replace('"router.', f'"{stem}.'))
    done = subprocess.run(
        [sys.executable, "-m", "commcp_apps", "router", "--config", str(config)],
        cwd=ROOT, capture_output=True, text=True, timeout=50, check=False,
    )  # fmt: skip
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1, lines
    assert f"{stem}.pem: certificate expired on 2021-01-01" in lines[0]


def _der(path: Path) -> bytes:
    import ssl

    return ssl.PEM_cert_to_DER_cert(path.read_text())
