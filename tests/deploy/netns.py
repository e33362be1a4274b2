"""A little site of Linux network namespaces for the deployment tests: one namespace per
process (router, sim, worker, robots, a rogue), each with a veth pair into a bridge that
lives in a namespace of its own, so the host's own network is never touched.

:func:`netns_unavailable` says why the tests cannot run here (not root, no ``ip``,
``ip netns add`` refused); :class:`Site` builds the namespaces and removes them, with every
process it started, on every path (its ``close`` is idempotent and is called by a fixture
finalizer).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from tests.conftest import stop_process_groups

ROOT = Path(__file__).resolve().parents[2]
SUBNET = "10.231.{}.{}"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def netns_unavailable() -> str:
    """Why network-namespace tests cannot run here ('' when they can)."""
    if sys.platform != "linux":
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "network-namespace tests need root (ip netns add)"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    probe = f"ccp-probe-{os.getpid()}"
    done = _ip("netns", "add", probe, check=False)
    if done.returncode != 0:
        return f"`ip netns add` refused: {done.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return ""


@dataclass
class Site:
    """Namespaces ``<tag>-<name>`` on one bridge, addresses 10.231.<net>.<host>."""

    names: list[str]
    net: int = 7
    tag: str = field(default_factory=lambda: f"ccp{os.getpid() % 100000}")
    addresses: dict[str, str] = field(default_factory=dict)
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    _made: list[str] = field(default_factory=list)

    def ns(self, name: str) -> str:
        return f"{self.tag}-{name}"

    def build(self) -> Site:
        hub = self.ns("hub")
        self._add(hub)
        _ip("-n", hub, "link", "add", "br0", "type", "bridge")
        _ip("-n", hub, "link", "set", "br0", "up")
        for i, name in enumerate(self.names, start=1):
            ns, veth = self.ns(name), f"v{i}"
            self._add(ns)
            _ip("-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", veth, "netns", hub)
            _ip("-n", hub, "link", "set", veth, "master", "br0")
            _ip("-n", hub, "link", "set", veth, "up")
            address = SUBNET.format(self.net, i)
            _ip("-n", ns, "addr", "add", f"{address}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            self.addresses[name] = address
        return self

    def _add(self, ns: str) -> None:
        _ip("netns", "add", ns)
        self._made.append(ns)

    def start(self, name: str, args: list[str], log: Path) -> subprocess.Popen[bytes]:
        """``python args...`` inside ``name``'s namespace, output to ``log``."""
        with log.open("wb") as out:
            proc = subprocess.Popen(
                ["ip", "netns", "exec", self.ns(name), sys.executable, *args],
                cwd=ROOT,
                stdout=out,
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)},
                start_new_session=True,
            )
        self.procs.append(proc)
        return proc

    def run(self, name: str, args: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
        """``python args...`` inside ``name``'s namespace, to its end."""
        return subprocess.run(
            ["ip", "netns", "exec", self.ns(name), sys.executable, *args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)},
            check=False,
        )

    def stop_processes(self) -> None:
        stop_process_groups(self.procs)
        self.procs.clear()

    def close(self) -> None:
        """Every process stopped, every namespace deleted (its veths go with it)."""
        self.stop_processes()
        for ns in reversed(self._made):
            pids = _ip("netns", "pids", ns, check=False).stdout.split()
            for pid in pids:  # anything left behind in the namespace
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            _ip("netns", "del", ns, check=False)
        self._made.clear()
