"""Real network separation: router, sim, worker and two agents each in a Linux network
namespace of their own (veth pairs on a bridge), talking mutual TLS through the router
with the access control of ``commcp deploy``; a rogue in a sixth namespace.

Skipped, saying why, where network namespaces are not available (not root, no ``ip``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from commcp_apps.deploy.certs import make_all
from tests.deploy.netns import ROOT, Site, netns_unavailable

WHY = netns_unavailable()
pytestmark = [pytest.mark.skipif(bool(WHY), reason=WHY or "available"), pytest.mark.slow]

RUN = "netns"
EPISODE = ["--run", RUN, "--seed", "11", "--scene.seed=4", "--time.t_max=300", "--agent.log_decisions=false"]
NAMES = ["router", "sim", "worker", "r0", "r1", "rogue"]
PORT = 7447


def comparable(path: Path) -> dict[str, Any]:
    """A result without what differs between two runs of one episode (wall time, run id)."""
    result: dict[str, Any] = json.loads(path.read_text())
    result.pop("wall_time_s")
    result.pop("run")
    return result


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Site, Path]]:
    place = Site(NAMES)
    try:
        place.build()
        certs = tmp_path_factory.mktemp("certs")
        make_all(certs, 2, [place.addresses["router"]], [f"tls/{place.addresses['router']}:{PORT}"])
        yield place, certs
    finally:
        place.close()


@pytest.fixture(scope="module")
def loopback_result(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The same episode in loopback peer mode (``commcp up``, no TLS)."""
    out = tmp_path_factory.mktemp("loopback") / "result.json"
    done = subprocess.run(
        [sys.executable, "-m", "commcp_apps", "up", "--robots", "2", "--method", "commcp", *EPISODE,
         f"--output.results={out}"],
        cwd=ROOT, capture_output=True, text=True, timeout=400, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return comparable(out)


def endpoint(place: Site) -> str:
    return f"tls/{place.addresses['router']}:{PORT}"


def secure_episode(place: Site, certs: Path, logs: Path, rogue: list[str] | None = None) -> Path:
    """One episode with every process in its namespace, client mode, mutual TLS through the router."""
    out = logs / "result.json"
    connect = ["--mode", "client", "--connect", endpoint(place), "--bus.connect_timeout_s=60"]
    try:
        place.start(
            "router", ["-m", "commcp_apps", "router", "--config", str(certs / "router.json5")], logs / "router.log"
        )
        time.sleep(1.0)
        sim = place.start(
            "sim",
            ["-m", "commcp_apps", "sim", *EPISODE, *connect, "--zenoh-config", str(certs / "sim.json5"),
             f"--output.results={out}"],
            logs / "sim.log",
        )  # fmt: skip
        place.start(
            "worker",
            ["-m", "commcp_apps", "worker", *connect, "--zenoh-config", str(certs / "worker.json5")],
            logs / "worker.log",
        )
        for rid in ("r0", "r1"):
            args = [
                "-m",
                "commcp_apps",
                "agent",
                "--robot",
                rid,
                *EPISODE,
                *connect,
                "--zenoh-config",
                str(certs / f"{rid}.json5"),
            ]
            place.start(rid, args, logs / f"{rid}.log")
        attacker = place.start("rogue", rogue, logs / "rogue.log") if rogue else None
        assert sim.wait(timeout=400) == 0, (logs / "sim.log").read_text()[-3000:]
        if attacker is not None:
            attacker.wait(timeout=120)
        return out
    finally:
        place.stop_processes()


def rogue_args(place: Site, config: str, out: Path, seconds: float = 20.0) -> list[str]:
    return [str(ROOT / "tests/deploy/rogue.py"), "--endpoint", endpoint(place), "--config", config,
            "--run", RUN, "--out", str(out), "--seconds", str(seconds)]  # fmt: skip


@pytest.mark.timeout(900)
def test_a_secure_episode_across_namespaces_matches_loopback_even_under_attack(
    site: tuple[Site, Path], loopback_result: dict[str, Any], tmp_path: Path
) -> None:
    """mTLS + ACL through the router gives the loopback episode's results, result for result,
    while a rogue holding r1's certificate forges answers and steps for r0 all along."""
    place, certs = site
    report_path = tmp_path / "rogue.json"
    result = secure_episode(place, certs, tmp_path, rogue_args(place, str(certs / "r1.json5"), report_path))
    assert comparable(result) == loopback_result
    report = json.loads(report_path.read_text())
    assert report["opened"] and report.get("episode_ok"), report  # r1's certificate works where r1 may go
    assert report["heard_before"].get("r0", -1) >= 0, report  # and hears partners' publications
    assert report["published"] > 0 and report["step_queries"] > 0 and report.get("replayed"), report
    assert report["step_replies_ok"] == 0, report  # no forged step reached the sim: nothing came back
    r0_log = (tmp_path / "r0.log").read_text()
    # what the rogue sends under r1's key reaches r0's inbox (its far-future forgery is dropped
    # there, unread); its replays of seqs r0 had already used are dropped for their seq, uncounted
    assert "dropped r1's seq" in r0_log and "beyond" in r0_log, r0_log[-2000:]
    r1_log = (tmp_path / "r1.log").read_text()
    # nothing forged under r0's keys got through: r1's inbox dropped none of "r0's" publications
    # (a gap that r1 waits for and recovers from r0's history is normal: r1 may subscribe late)
    dropped = [line for line in r1_log.splitlines() if " agents.inbox: " in line and "dropped r0's" in line]
    assert not dropped, "\n".join(dropped)


@pytest.mark.timeout(120)
def test_a_peer_without_a_certificate_is_refused(site: tuple[Site, Path], tmp_path: Path) -> None:
    place, certs = site
    bare = tmp_path / "bare.json5"
    bare.write_text(json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(certs / "ca.pem")}}}}))
    try:
        place.start(
            "router", ["-m", "commcp_apps", "router", "--config", str(certs / "router.json5")], tmp_path / "router.log"
        )
        time.sleep(1.0)
        report_path = tmp_path / "rogue.json"
        done = place.run("rogue", [*rogue_args(place, str(bare), report_path, 1.0), "--wait-s", "1"], timeout=60)
        assert done.returncode == 0, done.stderr[-2000:]
        report = json.loads(report_path.read_text())
        assert report["opened"] is False and "cannot connect" in report["error"], report
        # the same client with r1's certificate is let in: the refusal was the certificate
        done = place.run(
            "rogue", [*rogue_args(place, str(certs / "r1.json5"), report_path, 0.5), "--wait-s", "0.5"], timeout=60
        )
        assert json.loads(report_path.read_text())["opened"] is True, done.stderr[-2000:]
    finally:
        place.stop_processes()


@pytest.mark.timeout(900)
def test_a_two_host_site_from_the_manifest_runs_the_loopback_episode(
    loopback_result: dict[str, Any], tmp_path: Path
) -> None:
    """``commcp deploy up site.toml --host a`` / ``--host b`` in two namespaces, as deploy/README.md
    tells a newcomer: router, sim and r0 on a; the worker and r1 on b; the secure profile."""
    place = Site(["a", "b"], net=8, tag=f"ccp{os.getpid() % 100000}h")
    try:
        place.build()
        certs = tmp_path / "certs"
        router = f"tls/{place.addresses['a']}:{PORT}"
        make_all(certs, 2, [place.addresses["a"]], [router])
        out = tmp_path / "result.json"
        overrides = [o.lstrip("-") for o in EPISODE[4:]] + ["seed=11", "agent.method=commcp", f"output.results={out}"]
        manifest = tmp_path / "site.toml"
        manifest.write_text(
            f'[site]\nrun = "{RUN}"\nrobots = 2\nrouter = "{router}"\ncerts = "certs"\n'
            f"overrides = {json.dumps(overrides)}\n\n"
            '[hosts.a]\nprocesses = ["router", "sim", "r0"]\n\n[hosts.b]\nprocesses = ["worker", "r1"]\n'
        )
        b = place.start("b", ["-m", "commcp_apps", "deploy", "up", str(manifest), "--host", "b"], tmp_path / "b.log")
        a = place.start("a", ["-m", "commcp_apps", "deploy", "up", str(manifest), "--host", "a"], tmp_path / "a.log")
        assert a.wait(timeout=600) == 0, (tmp_path / "a.log").read_text()[-3000:]
        assert b.poll() is None, (tmp_path / "b.log").read_text()[-3000:]  # host b runs until stopped
        assert comparable(out) == loopback_result
        assert "secure profile" in (tmp_path / "a.log").read_text()
    finally:
        place.close()


@pytest.mark.timeout(120)
def test_the_router_takes_user_password_authentication_from_its_file(site: tuple[Site, Path], tmp_path: Path) -> None:
    """`commcp router --config` with TLS (server side) and a user/password dictionary: the right
    password gets in, a wrong one is refused."""
    place, certs = site
    (tmp_path / "users.txt").write_text("r0:s3cret\n")
    tls = {"root_ca_certificate": str(certs / "ca.pem")}
    router = {
        "listen": {"endpoints": [endpoint(place)]},
        "transport": {
            "link": {"tls": {**tls, "listen_private_key": str(certs / "router.key"),
                             "listen_certificate": str(certs / "router.pem")}},
            "auth": {"usrpwd": {"dictionary_file": str(tmp_path / "users.txt")}},
        },
    }  # fmt: skip
    (tmp_path / "router.json5").write_text(json.dumps(router))
    report_path = tmp_path / "client.json"
    try:
        place.start(
            "router",
            ["-m", "commcp_apps", "router", "--config", str(tmp_path / "router.json5")],
            tmp_path / "router.log",
        )
        time.sleep(1.0)
        for password, opens in (("wrong", False), ("s3cret", True)):
            client = tmp_path / f"{password}.json5"
            auth = {"usrpwd": {"user": "r0", "password": password}}
            client.write_text(json.dumps({"transport": {"link": {"tls": tls}, "auth": auth}}))
            done = place.run(
                "rogue", [*rogue_args(place, str(client), report_path, 0.2), "--wait-s", "0.2"], timeout=60
            )
            assert json.loads(report_path.read_text())["opened"] is opens, done.stderr[-2000:]
    finally:
        place.stop_processes()
