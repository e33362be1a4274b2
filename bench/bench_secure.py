"""Secure profile against loopback peer mode, measured in one run (needs root and ``ip netns``).

Usage: python bench/bench_secure.py [--pings N] [--out FILE.json]

1. agent→agent latency: robot r0 publishes a small payload on its ``status`` key, r1 echoes it
   on its own; r0 times the round trip (one-way = RTT / 2), one ping in flight at a time.
   *secure*: r0 and r1 in network namespaces of their own, clients of a router in a third,
   mutual TLS with their own certificates and the access control of ``commcp deploy certs``;
   *loopback*: two peers on one Unix socket, as ``commcp up`` runs them.
2. episode wall time: the same procedural episode (seed 11, scene seed 4, T_max 300 s,
   oracle models) through the secure namespaces site and with ``commcp up``.

The machine may be shared: the script prints ``uptime`` before and after.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from commcp_apps.deploy.certs import make_all  # noqa: E402
from commcp_apps.launcher import local_hub, socket_dir  # noqa: E402
from commcp_runtime.bus import Bus, BusConfig  # noqa: E402
from commcp_runtime.config.bus import BusMode  # noqa: E402
from tests.deploy.netns import Site, netns_unavailable  # noqa: E402
from tests.deploy.test_netns import EPISODE, PORT, secure_episode  # noqa: E402

RUN = "netns"
PING, ECHO = f"commcp/{RUN}/robot/r0/status", f"commcp/{RUN}/robot/r1/status"


async def echo(config: BusConfig) -> None:
    async with await Bus.open(config) as bus:
        bus.subscribe_callback(PING, lambda s: bus.publish(ECHO, s.payload))
        await asyncio.Event().wait()


async def ping(config: BusConfig, n: int) -> list[float]:
    async with await Bus.open(config) as bus:
        got: asyncio.Queue[bytes] = asyncio.Queue()
        bus.subscribe_callback(ECHO, lambda s: got.put_nowait(s.payload))
        await asyncio.sleep(1.0)
        rtts: list[float] = []
        for i in range(n + 20):  # the first 20 warm up
            started = time.perf_counter()
            bus.publish(PING, i.to_bytes(4, "big") + b"x" * 196)
            while True:
                payload = await asyncio.wait_for(got.get(), 10.0)
                if int.from_bytes(payload[:4], "big") == i:
                    break
            if i >= 20:
                rtts.append(time.perf_counter() - started)
        return rtts


def summary(rtts: list[float]) -> dict[str, float]:
    one_way = sorted(r / 2 * 1e3 for r in rtts)
    return {"p50_ms": statistics.median(one_way), "p90_ms": one_way[int(0.9 * len(one_way))], "n": len(one_way)}


def role_main(args: argparse.Namespace) -> int:
    mode: BusMode = "client" if args.zenoh_config else "peer"
    listen = (args.listen,) if args.listen else ()
    config = BusConfig(mode=mode, listen=listen, connect=tuple(args.connect), zenoh_config=args.zenoh_config)
    if args.role == "echo":
        asyncio.run(echo(config))
        return 0
    print(json.dumps(summary(asyncio.run(ping(config, args.pings)))))
    return 0


def role(place: Site | None, name: str, args: list[str]) -> list[str]:
    cmd = [sys.executable, str(Path(__file__).resolve()), *args]
    return ["ip", "netns", "exec", place.ns(name), *cmd] if place else cmd


def latency(place: Site | None, pings: int, extra_echo: list[str], extra_ping: list[str]) -> dict[str, float]:
    echo_proc = subprocess.Popen(role(place, "r1", ["--role", "echo", *extra_echo]), cwd=ROOT)
    try:
        time.sleep(1.5)
        done = subprocess.run(
            role(place, "r0", ["--role", "ping", "--pings", str(pings), *extra_ping]),
            cwd=ROOT, capture_output=True, text=True, timeout=300, check=True,
        )  # fmt: skip
        return dict(json.loads(done.stdout.strip().splitlines()[-1]))
    finally:
        echo_proc.terminate()
        echo_proc.wait(timeout=10)


def loopback_episode(out: Path) -> float:
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "commcp_apps", "up", "--robots", "2", "--method", "commcp", *EPISODE,
         f"--output.results={out}"],
        cwd=ROOT, capture_output=True, check=True, timeout=600,
    )  # fmt: skip
    return time.perf_counter() - started


def measure(pings: int) -> dict[str, object]:
    report: dict[str, object] = {"uptime_before": subprocess.getoutput("uptime")}
    place = Site(["router", "sim", "worker", "r0", "r1", "rogue"], net=9, tag="ccpbench")
    with tempfile.TemporaryDirectory() as tmp, socket_dir() as sockets:
        logs = Path(tmp)
        try:
            place.build()
            certs = logs / "certs"
            router = f"tls/{place.addresses['router']}:{PORT}"
            make_all(certs, 2, [place.addresses["router"]], [router])
            hub = local_hub(sockets)
            report["latency_loopback_peer"] = latency(None, pings, ["--listen", hub], ["--connect", hub])
            rp = place.start(
                "router", ["-m", "commcp_apps", "router", "--config", str(certs / "router.json5")], logs / "r.log"
            )
            time.sleep(1.0)
            tls = ["--connect", router, "--zenoh-config"]
            report["latency_secure_router"] = latency(
                place, pings, [*tls, str(certs / "r1.json5")], [*tls, str(certs / "r0.json5")]
            )
            rp.terminate()
            rp.wait(timeout=10)
            started = time.perf_counter()
            result = json.loads(secure_episode(place, certs, logs).read_text())
            report["episode_secure"] = {"elapsed_s": time.perf_counter() - started, "sim_wall_s": result["wall_time_s"]}
            elapsed = loopback_episode(logs / "loop.json")
            loop = json.loads((logs / "loop.json").read_text())
            report["episode_loopback"] = {"elapsed_s": elapsed, "sim_wall_s": loop["wall_time_s"]}
            same = {k: v for k, v in result.items() if k not in ("wall_time_s", "run")} == {
                k: v for k, v in loop.items() if k not in ("wall_time_s", "run")
            }
            report["results_identical"] = same
        finally:
            place.close()
    report["uptime_after"] = subprocess.getoutput("uptime")
    return report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--role", choices=("echo", "ping"))
    parser.add_argument("--pings", type=int, default=500)
    parser.add_argument("--listen", default="")
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--zenoh-config", default="")
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    if args.role:
        return role_main(args)
    why = netns_unavailable()
    if why:
        print(f"bench_secure: {why}", file=sys.stderr)
        return 2
    report = measure(args.pings)
    text = json.dumps(report, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
