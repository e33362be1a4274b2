"""Bus benchmark: Zenoh pub/sub and query latency between two processes, Observation codec.

Usage: python bench/bench_bus.py [--round-trips N] [--rounds N] [--frames N]

The script opens a Bus listening on a free loopback port and starts itself again as the
peer process (``--peer ENDPOINT``; it connects there, multicast off). The peer echoes
pings, answers queries and acknowledges observation frames; every time is measured in
this process with ``perf_counter``, so one-way latency is reported as RTT / 2. The peer
is stopped on every path (stdin closed, then SIGTERM / SIGKILL of its process group).
Each latency figure is pooled over ``--rounds`` rounds; the p50 range across rounds is
printed as a noise indicator (the CPUs are shared).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from commcp_apps.launcher import local_hub, socket_dir
from commcp_runtime.bus import Bus, BusConfig, Sample, Subscription
from commcp_runtime.schema import Observation

ROOT = Path(__file__).resolve().parent.parent
PING, PONG = "bench/bus/ping", "bench/bus/pong"
QUERY = "bench/bus/query"
OBS, OBS_ACK = "bench/bus/obs", "bench/bus/obs-ack"
ALIVE = "bench/bus/alive/peer"
SMALL = 64
WIDTH, HEIGHT = 640, 480


# --- the peer process -------------------------------------------------------------------


async def run_peer(endpoint: str) -> None:
    """Echo pings, answer queries, ack frames; exit when stdin closes."""
    async with await Bus.open(BusConfig(listen=(), connect=(endpoint,))) as bus:

        def pong(sample: Sample) -> None:
            bus.publish(PONG, sample.payload)

        def ack(sample: Sample) -> None:
            bus.publish(OBS_ACK, len(sample.payload).to_bytes(8, "little"))

        async def echo(_key: str, payload: bytes) -> bytes:
            return payload

        bus.subscribe_callback(PING, pong)
        bus.subscribe_callback(OBS, ack)
        bus.queryable(QUERY, echo)
        bus.declare_token(ALIVE)
        await asyncio.to_thread(sys.stdin.buffer.read)


@contextlib.contextmanager
def peer_process(endpoint: str) -> Iterator[subprocess.Popen[bytes]]:
    """The peer as a child process, always stopped on exit."""
    proc = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--peer", endpoint],
        cwd=ROOT, stdin=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    try:
        yield proc
    finally:
        stop_child(proc)


def stop_child(proc: subprocess.Popen[bytes]) -> None:
    if proc.stdin is not None:
        with contextlib.suppress(OSError):
            proc.stdin.close()
    for sig in (None, signal.SIGTERM, signal.SIGKILL):
        if sig is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=5)
            return
        except subprocess.TimeoutExpired:
            continue


# --- statistics and printing -------------------------------------------------------------


@dataclass(frozen=True)
class Stats:
    p50_ms: float
    p99_ms: float
    n: int


def stats(seconds: list[float]) -> Stats:
    ms = np.asarray(seconds) * 1000.0
    return Stats(float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), len(ms))


def print_table(title: str, headers: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    print(f"\n{title}")
    for row in (headers, ["-" * w for w in widths], *rows):
        cells = [row[0].ljust(widths[0]), *(c.rjust(w) for c, w in zip(row[1:], widths[1:], strict=True))]
        print("  ".join(cells).rstrip())


# --- measurements ---------------------------------------------------------------------


async def timed_loop(once: Callable[[], Awaitable[object]], n: int) -> list[float]:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        await once()
        times.append(time.perf_counter() - start)
    return times


def drain(sub: Subscription) -> None:
    while sub.get_nowait() is not None:
        pass


async def round_trip(bus: Bus, sub: Subscription, key: str, payload: bytes) -> Sample:
    bus.publish(key, payload)
    return await sub.get(timeout=10.0)


async def wait_echo(bus: Bus, sub: Subscription) -> None:
    """Ping until the peer's echo comes back (its subscription has reached us)."""
    for _ in range(100):
        bus.publish(PING, b"x" * SMALL)
        with contextlib.suppress(TimeoutError):
            await sub.get(timeout=0.2)
            break
    else:
        raise RuntimeError("the peer never echoed a ping")
    await asyncio.sleep(0.2)
    drain(sub)


async def rounds_of(once: Callable[[], Awaitable[object]], rounds: int, n: int, warmup: int) -> list[list[float]]:
    await timed_loop(once, warmup)
    return [await timed_loop(once, n) for _ in range(rounds)]


def latency_rows(name: str, per_round: list[list[float]], halve: bool) -> list[list[str]]:
    pooled = stats([t for r in per_round for t in r])
    p50s = [stats(r).p50_ms for r in per_round]
    rows = [[f"{name} RTT", str(pooled.n), f"{pooled.p50_ms:.3f}", f"{pooled.p99_ms:.3f}",
             f"{min(p50s):.3f}-{max(p50s):.3f}"]]  # fmt: skip
    if halve:
        rows.append([f"{name} one-way (RTT/2)", str(pooled.n), f"{pooled.p50_ms / 2:.3f}",
                     f"{pooled.p99_ms / 2:.3f}", f"{min(p50s) / 2:.3f}-{max(p50s) / 2:.3f}"])  # fmt: skip
    return rows


def make_observation(rng: np.random.Generator) -> Observation:
    return Observation(
        run="bench", sender="sim", seq=1, sim_time=1.0, robot="r0", step=1, pose=(1.0, 2.0, 0.5),
        rgb=rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8),
        depth=rng.uniform(0.1, 10.0, (HEIGHT, WIDTH)).astype(np.float32),
        instance=rng.integers(0, 500, (HEIGHT, WIDTH), dtype=np.int32),
        visible=(), marks=(), path_length=0.0, reason="",
    )  # fmt: skip


def median_s(fn: Callable[[], object], n: int) -> float:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def codec_rows(obs: Observation, n: int) -> tuple[bytes, list[list[str]], float]:
    payload = obs.to_bytes()
    mb = len(payload) / 1e6
    enc = median_s(obs.to_bytes, n)
    dec = median_s(lambda: Observation.from_bytes(payload), n)
    rows = [[name, f"{s * 1000:.2f}", f"{mb / s:.0f}"] for name, s in (("encode to_bytes", enc),
                                                                     ("decode from_bytes", dec))]  # fmt: skip
    return payload, rows, enc + dec


# --- main ---------------------------------------------------------------------------------


async def bench(args: argparse.Namespace) -> None:
    with socket_dir() as sockets:  # the transport of local runs: a Unix socket this process binds
        await _bench_on(local_hub(sockets, "bench"), args)


async def _bench_on(endpoint: str, args: argparse.Namespace) -> None:
    print(f"  transport: {endpoint.split('/')[0]}")
    async with await Bus.open(BusConfig(listen=(endpoint,))) as bus:
        pongs, acks = bus.subscribe(PONG), bus.subscribe(OBS_ACK)
        with peer_process(endpoint):
            await bus.wait_for_member(ALIVE, 30.0)
            await wait_echo(bus, pongs)
            await measure(bus, pongs, acks, args)


async def measure(bus: Bus, pongs: Subscription, acks: Subscription, args: argparse.Namespace) -> None:
    small = bytes(range(SMALL))
    n, rounds = args.round_trips, args.rounds
    pubsub = await rounds_of(lambda: round_trip(bus, pongs, PING, small), rounds, n, 200)
    query = await rounds_of(lambda: bus.query_one(QUERY, small, timeout=10.0), rounds, n, 200)
    obs = make_observation(np.random.default_rng(0))
    payload, codec, codec_s = codec_rows(obs, args.frames)
    frames = await rounds_of(lambda: round_trip(bus, acks, OBS, payload), rounds, args.frames, 10)
    rows = [*latency_rows(f"pub/sub {SMALL} B ping-pong", pubsub, halve=True),
            *latency_rows(f"query {SMALL} B (queryable echo)", query, halve=False)]  # fmt: skip
    print_table(f"Latency between two processes, loopback TCP ({rounds} rounds x {n}; ms)",
                ["measure", "n", "p50", "p99", "p50 range/round"], rows)  # fmt: skip
    print_table(f"Observation {WIDTH}x{HEIGHT} rgb+depth+instance codec, in-process "
                f"({len(payload) / 1e6:.2f} MB; median of {args.frames})",
                ["step", "ms/msg", "MB/s"], codec)  # fmt: skip
    print_observation_transfer(frames, pubsub, payload, codec_s)


def print_observation_transfer(
    frames: list[list[float]], pubsub: list[list[float]], payload: bytes, codec_s: float
) -> None:
    frame = stats([t for r in frames for t in r])
    small_one_way = stats([t for r in pubsub for t in r]).p50_ms / 2
    one_way = frame.p50_ms - small_one_way
    mb = len(payload) / 1e6
    rows = [
        ["publish -> peer receives -> 8 B ack back", f"{frame.p50_ms:.2f}", f"{frame.p99_ms:.2f}", ""],
        ["one-way transfer (minus small one-way)", f"{one_way:.2f}", "", f"{mb / one_way * 1000:.0f}"],
        ["encode + transfer + decode", f"{one_way + codec_s * 1000:.2f}", "", ""],
    ]
    print_table(f"Observation pub/sub between processes ({mb:.2f} MB payload, n={frame.n}; ms)",
                ["measure", "p50", "p99", "MB/s"], rows)  # fmt: skip
    ratio = one_way / small_one_way
    print(
        f"\nratios: frame one-way / {SMALL} B one-way = {ratio:.1f}x; "
        f"codec (enc+dec) / transfer = {codec_s * 1000 / one_way:.2f}x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--round-trips", type=int, default=2000, help="round trips per round (64 B)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds per latency figure")
    parser.add_argument("--frames", type=int, default=40, help="observation frames per round / codec runs")
    parser.add_argument("--peer", metavar="ENDPOINT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.peer:
        asyncio.run(run_peer(args.peer))
        return
    print(f"cpus={os.cpu_count()} load1={os.getloadavg()[0]:.2f} python={sys.version.split()[0]}")
    asyncio.run(bench(args))
    print(f"load1 after={os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
