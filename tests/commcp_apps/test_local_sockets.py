"""A local run listens only inside its own 0700 socket directory: no process ``commcp up``
(or ``eval run``, ``commcp calibrate``) starts has a listening TCP socket, so no other local
user can join its Zenoh network as a peer."""

from __future__ import annotations

import contextlib
import os
import re
import stat
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from commcp_apps.calibrate import calibrate_bus
from commcp_apps.launcher import local_hub, local_peer
from commcp_apps.up import process_specs
from commcp_runtime.config import load_config
from commcp_runtime.config.bus import unix_socket_path
from commcp_runtime.errors import CommCPError
from tests.commcp_apps.test_orphans import descendants
from tests.conftest import ROOT, stop_process_groups

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads Linux's /proc/net")

TCP_LISTEN = "0A"  # /proc/net/tcp's state column
SO_ACCEPTCON = 0x10000  # /proc/net/unix's flags column: a listening socket


def socket_inodes(pid: int) -> set[int]:
    """The inodes of the sockets ``pid`` holds open (none once it is gone)."""
    inodes: set[int] = set()
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return inodes
    for fd in fds:
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[len("socket:[") : -1]))
    return inodes


def tcp_listeners() -> dict[int, str]:
    """Every listening TCP socket of this network namespace: inode -> local address (hex)."""
    found: dict[int, str] = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table, encoding="ascii") as lines:
            next(lines)
            for line in lines:
                cols = line.split()
                if cols[3] == TCP_LISTEN:
                    found[int(cols[9])] = cols[1]
    return found


def unix_listeners() -> dict[int, str]:
    """Every listening unix socket: inode -> its path ("" for an unnamed one)."""
    found: dict[int, str] = {}
    with open("/proc/net/unix", encoding="utf-8", errors="replace") as lines:
        next(lines)
        for line in lines:
            cols = line.split(maxsplit=7)
            if int(cols[3], 16) & SO_ACCEPTCON:
                found[int(cols[6])] = cols[7].strip() if len(cols) > 7 else ""
    return found


def process_name(pid: int) -> str:
    """``agent --robot r0 ...`` for ``python -m commcp_apps agent --robot r0 ...``; the bench's
    forked processes all carry their fork server's command line."""
    try:
        argv = [a.decode(errors="replace") for a in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")]
    except OSError:
        return f"pid {pid}"
    if any("multiprocessing.forkserver" in a for a in argv):
        return f"the fork server or a process it forked (pid {pid})"
    return " ".join(argv[3:7]) or f"pid {pid}"


def tcp_address(hex_address: str) -> str:
    """``0100007F:1F90`` (/proc/net/tcp's form) as ``127.0.0.1:8080``; IPv6 ones as they are."""
    host, port = hex_address.split(":")
    if len(host) == 8:
        host = ".".join(str(b) for b in bytes.fromhex(host)[::-1])
    return f"{host}:{int(port, 16)}"


@dataclass
class Listening:
    """What a command and the processes it started were seen listening on, over its whole run."""

    tcp: set[str] = field(default_factory=set)  # "<process>: <address>"
    unix: dict[str, set[str]] = field(default_factory=dict)  # process -> socket paths
    pids: set[int] = field(default_factory=set)  # processes seen listening on a unix socket
    modes: dict[Path, int] = field(default_factory=dict)  # a socket's directory -> its mode

    def sample(self, root: int) -> None:
        tcp, unix = tcp_listeners(), unix_listeners()
        for pid in {root} | descendants(root):
            name = "the command itself" if pid == root else process_name(pid)
            for inode in socket_inodes(pid):
                if inode in tcp:
                    self.tcp.add(f"{name}: {tcp_address(tcp[inode])}")
                if inode in unix:
                    self._unix(pid, name, unix[inode])

    def _unix(self, pid: int, name: str, path: str) -> None:
        self.pids.add(pid)
        self.unix.setdefault(name, set()).add(path)
        directory = Path(path).parent
        if directory not in self.modes and path.startswith("/"):
            with contextlib.suppress(OSError):  # gone meanwhile: seen at the next socket
                self.modes[directory] = stat.S_IMODE(directory.stat().st_mode)

    def paths(self) -> set[str]:
        return {path for found in self.unix.values() for path in found}

    def check(self) -> set[Path]:
        """No TCP listener; every unix socket in a directory of mode 0700 (only its owner
        may connect): those directories."""
        assert not self.tcp, f"listening TCP sockets: {sorted(self.tcp)}"
        directories = {Path(p).parent for p in self.paths()}
        for directory in directories:
            assert self.modes.get(directory) == 0o700, f"{directory} has mode {self.modes.get(directory, -1):o}"
        return directories

    def zenoh_directories(self) -> set[Path]:
        """The directories of the Zenoh sockets (``*.sock``: ``commcp_apps.launcher.local_hub``)."""
        return {Path(p).parent for p in self.paths() if p.endswith(".sock")}


def watch(tmp_path: Path, *args: str, timeout_s: float = 240) -> tuple[Listening, str]:
    """Run ``commcp ARGS`` to its end (exit 0), sampling what it and its processes listen on;
    those sockets and its output."""
    log_path = tmp_path / "commcp.log"
    with log_path.open("wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "commcp_apps", *args], cwd=tmp_path, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "PYTHONPATH": str(ROOT), "RERUN": "off"})  # fmt: skip
    seen = Listening()
    try:
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None and time.monotonic() < deadline:
            seen.sample(proc.pid)
            time.sleep(0.2)
    finally:
        stop_process_groups([proc])
    output = log_path.read_text(errors="replace")
    assert proc.returncode == 0, output[-3000:]
    return seen, output


def dataset(tmp_path: Path, *flags: str) -> Path:
    out = tmp_path / "mmeqa"
    argv = [sys.executable, "-m", "commcp_apps", "dataset", "generate", "--out", str(out), *flags]
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.slow
def test_commcp_up_listens_only_on_unix_sockets_in_its_private_directory(tmp_path: Path) -> None:
    seen, output = watch(tmp_path, "up", "--robots", "2", "--seed", "3", "--time.t_max=60")
    hub = re.search(r"; bus unixsock-stream/(\S+);", output)
    assert hub is not None and seen.check() == {Path(hub.group(1)).parent}, seen.unix
    names = " | ".join(sorted(seen.unix))
    for who in ("sim", "worker", "--robot r0", "--robot r1"):  # every child, its session open
        assert who in names, f"{who} never seen listening; seen: {names}\n{output[-3000:]}"


@pytest.mark.slow
def test_an_eval_run_listens_only_on_unix_sockets_in_its_private_directory(
    tmp_path: Path, benchmark_data: Path
) -> None:
    """The shared worker, and the episode's sim host and agents forked from the fork server."""
    args = ["--quick", "--scenes", "1", "--seeds", "1", "--methods", "commcp", "--jobs", "1", "--time.t_max=5"]
    seen, _output = watch(tmp_path, "eval", "run", "results", *args, "--data", str(benchmark_data))
    directories = seen.check()  # the bench's sockets, and multiprocessing's fork server's own (pymp-*)
    assert len(seen.zenoh_directories()) == 1 and all(
        d in seen.zenoh_directories() or d.name.startswith("pymp-") for d in directories
    ), seen.unix
    assert len(seen.pids) >= 4, seen.unix  # the worker, the sim host, r0, r1


def test_calibrate_listens_on_nothing_and_its_worker_only_in_a_private_directory(tmp_path: Path) -> None:
    data = dataset(tmp_path, "--test-scenes", "0", "--calibration-scenes", "1")
    llm = ["--models.llm.name=oracle", "--models.llm.backend=oracle", f"--conformal.thresholds={tmp_path / 't.json'}"]
    seen, _output = watch(tmp_path, "calibrate", "--data", str(data), *llm, "--max-pairs", "20", "--out", "th.json")
    assert len(seen.check()) == 1
    assert "the command itself" not in seen.unix and len(seen.pids) == 1, seen.unix  # the worker alone


def test_every_child_of_a_local_run_listens_on_its_own_socket_beside_the_hub() -> None:
    cfg = load_config(overrides=["robots.count=3", "models.replicas=2"])
    hub = "unixsock-stream//tmp/commcp-x/hub.sock"
    listen: dict[str, str] = {}
    for spec in process_specs(cfg, hub):
        assert spec.argv.count("--listen") == 1, spec.name
        listen[spec.name] = spec.argv[spec.argv.index("--listen") + 1]
    assert listen["sim"] == hub
    assert len(set(listen.values())) == len(listen)  # no two processes share a socket
    for endpoint in listen.values():
        path = unix_socket_path(endpoint)
        assert path is not None and Path(path).parent == Path("/tmp/commcp-x"), endpoint


def test_a_peer_socket_too_long_for_a_unix_socket_is_refused_naming_tmpdir() -> None:
    hub = local_hub(Path("/tmp") / ("d" * 90))  # 104 bytes: fits
    assert local_peer(hub, "r1") == f"unixsock-stream//tmp/{'d' * 90}/hub-r1.sock"  # 107 bytes: fits
    with pytest.raises(CommCPError, match=r"too long for a Unix socket \(108 bytes, at most 107\).*TMPDIR"):
        local_peer(hub, "r10")
    with pytest.raises(CommCPError, match="not a unixsock-stream/ endpoint"):
        local_peer("tcp/127.0.0.1:7447", "r0")


def test_calibrate_listens_on_nothing_unless_bus_listen_says_where() -> None:
    worker = ("unixsock-stream//tmp/commcp-x/calibrate.sock",)
    assert calibrate_bus(load_config(), worker, 0.0).listen == ()
    asked = load_config(overrides=["bus.listen=tcp/127.0.0.1:7460"])
    assert calibrate_bus(asked, worker, 0.0).listen == ("tcp/127.0.0.1:7460",)
