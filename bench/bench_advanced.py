"""zenoh.ext's AdvancedPublisher / AdvancedSubscriber against the project's hand-written recovery (issue 30).

Usage: python bench/bench_advanced.py [--tiny] [--parallel] [--only SECTION ...] [--pings N] [--flood N]
       [--hold-wait S] [--ablation]

The project numbers a robot's publications with one seq, which the barrier's marks name;
a receiver recovers a missed one from the sender's ``history`` (or the sim's record),
a restarted robot gets its own back from the sim's record, and what one sender can make a
receiver hold is bounded (agents/inbox.py, agents/links.py, agents/seqranges.py,
sim_host/faults.py, agents/rejoin.py). zenoh.ext offers a publication cache, history on
join, miss detection and heartbeats. Measured with Zenoh sessions opened from the
project's ``BusConfig`` (multicast scouting off), on loopback only: peers on a Unix-socket
hub, or clients of a router (a Unix socket; mutual TLS on 127.0.0.1 for the access control):

1. seqs: r0 publishes status and messages to r1 and r2 through advanced publishers, then
   restarts (a new session); what r1's advanced subscribers see: Zenoh's source and
   sequence number against the application's seq;
2. history: a subscriber joins after r0 published; what it gets, with the publisher
   alive, gone, or restarted;
3. acl: r0 publishes by ``session.put`` (as the project does), a declared publisher and an
   advanced one, r1 listens, then joins for history, through a router with the secure
   profile's access control (``commcp deploy certs``), as generated and with the rules the
   advanced pub/sub needs added (``--ablation``: each added rule left out in turn);
4. miss: the router is restarted while r0 publishes; what the subscriber recovers, when;
   and when the project's history queryable answers again;
5. hostile: a peer publishing on r0's key with forged source info (a sequence gap) and a
   cache queryable that never answers; what an advanced subscriber holds, in a child
   process of its own (RSS);
6. overhead: round trips (ping, echo) plain and advanced, payloads of 300 B to 40 kB.

The machine may be shared: the script prints ``uptime`` before and after. What the figures
decide: docs/architecture.md, "Recovery by hand, not by zenoh.ext (measured)"."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from collections import Counter
from functools import partial
from importlib.metadata import version
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from agents.inbox import RECOVER_AFTER_S, seq_ranges  # noqa: E402
from bench.advanced_hostile import hostile, hostile_child  # noqa: E402
from bench.advanced_zenoh import (  # noqa: E402
    RUN,
    Pace,
    Sessions,
    adv_pub,
    adv_rules,
    adv_sub,
    close,
    hub,
    in_children,
    pace,
    reached,
    router_locator,
    sessions,
    site,
    status,
    table,
    undeclare,
    uptime,
    wait_until,
)
from commcp_apps.launcher import local_hub, socket_dir  # noqa: E402
from commcp_runtime import keys  # noqa: E402
from commcp_runtime.config.bus import BusConfig  # noqa: E402


def seqs(s: Sessions, endpoint: str) -> None:
    seen: list[list[Any]] = []

    def on(sample: zenoh.Sample) -> None:
        info, key = sample.source_info, str(sample.key_expr).split("/robot/")[1]
        source = (f"{str(info.source_id.zid)[:8]}/{info.source_id.eid}", info.source_sn) if info else ("none", "none")
        seen.append([int(sample.payload.to_bytes()), key, *source])

    r1 = s.peer(endpoint)
    subs = [adv_sub(r1, key, on) for key in keys.robot_inbox(RUN, "r1")]
    seq, expected = 0, 0
    for rounds, targets in ((3, ("status", "r1", "r2")), (1, ("status", "r1"))):  # r0, then r0 restarted
        r0 = s.peer(endpoint)
        pubs = {
            t: adv_pub(r0, keys.robot_topic(RUN, "r0", "message", t) if t != "status" else status("r0"))
            for t in targets
        }
        time.sleep(pace.settle_s)
        for _ in range(rounds):
            for target in targets:
                pubs[target].put(str(seq).encode())
                seq += 1
                expected += target != "r2"
        wait_until(partial(reached, seen, expected), 3.0)
        close(r0)
    time.sleep(pace.quiet_s)
    for sub in subs:
        undeclare(sub)
    print(f"## 1. seqs: r0's publications 0..{seq - 1} (to r2: 2, 5, 8); r0 restarted before 9; what r1 gets\n")
    table(["app seq", "key", "Zenoh source (zid/eid)", "Zenoh sn"], sorted(seen))


def history_case(s: Sessions, endpoint: str, case: str, cache: int, published: int, life: str) -> list[Any]:
    key = keys.robot_topic(f"{RUN}{case}", "r0", "status")
    first = s.peer(endpoint)
    pub = adv_pub(first, key, cache)
    for i in range(published):
        pub.put(str(i).encode())
    if life != "alive":
        close(first)
    if life == "restarted":
        second = adv_pub(s.peer(endpoint), key, cache)
        for i in range(100, 102):  # the restarted publisher's
            second.put(str(i).encode())
    time.sleep(pace.settle_s)
    got: dict[int, float] = {}  # payload: arrival after the subscriber's declaration
    started = time.perf_counter()
    sub = adv_sub(s.peer(endpoint), key, lambda m: got.setdefault(int(m.payload.to_bytes()), time.perf_counter()))
    expected = 2 if life == "restarted" else 0 if life == "gone" else min(cache, published)
    wait_until(lambda: len(got) >= max(expected, 1), 2.0 if expected else pace.wait_s)
    time.sleep(pace.quiet_s)  # anything more would show up now
    undeclare(sub)
    times = sorted((t - started) * 1e3 for t in got.values())
    latency = f"{times[0]:.1f} / {times[-1]:.1f}" if times else "-"
    return [cache, published, life, f"{len(got)} ({seq_ranges(list(got)) or '-'})", latency]


def history(s: Sessions, endpoint: str) -> None:
    cases = [(16, 8, "alive"), (16, 40, "alive"), (16, 8, "gone"), (16, 8, "restarted")]
    cases = cases[::2] if pace.tiny else cases
    rows = [history_case(s, endpoint, str(i), *c) for i, c in enumerate(cases)]
    print("## 2. history on late join (peers on a Unix-socket hub)\n")
    head = [
        "cache max_samples",
        "published before join (0..)",
        "publisher",
        "delivered",
        "first / last after join (ms)",
    ]
    table(head, rows)


def acl_row(directory: Path, name: str, extra: list[tuple[str, dict[str, Any]]], n: int) -> list[Any]:
    row = Sessions()
    try:
        router = row.open(
            BusConfig(mode="router", listen=("tls/127.0.0.1:0",), zenoh_config=str(site(directory, name, extra))),
            admin=True,
        )
        at = router_locator(router)
        r0, r1 = str(directory / "r0.json5"), str(directory / "r1.json5")
        counts: Counter[bytes] = Counter()

        def count(sample: zenoh.Sample) -> None:
            counts[sample.payload.to_bytes().split(b" ")[0]] += 1

        listener = row.client(at, r1)
        plain = listener.declare_subscriber(status("r0"), count)
        by_put = row.client(at, r0)
        declared = row.client(at, r0).declare_publisher(status("r0"), congestion_control=zenoh.CongestionControl.BLOCK)
        advanced = adv_pub(row.client(at, r0), status("r0"))
        time.sleep(pace.settle_s)
        for i in range(n):
            by_put.put(status("r0"), f"put {i}".encode())
            declared.put(f"declared {i}".encode())
            advanced.put(f"advanced {i}".encode())
        wait_until(lambda: counts[b"put"] >= n, 10.0)  # the project's puts always pass: the others come with them
        time.sleep(pace.quiet_s)
        history: list[int] = []
        late = adv_sub(row.client(at, r1), status("r0"), lambda _: history.append(1))
        wait_until(lambda: len(history) >= n, pace.wait_s)
        undeclare(plain)
        undeclare(late)
        live = [f"{counts[kind]}/{n}" for kind in (b"put", b"declared", b"advanced")]
        return [name, *live, f"{len(history)}/{n}"]
    finally:
        row.close_all()


def acl(ablation: bool) -> None:
    with tempfile.TemporaryDirectory(prefix="commcp-acl-") as tmp:
        directory, n = Path(tmp), 5
        added = adv_rules("r0", "r1")
        rows = [acl_row(directory, "project", [], n), acl_row(directory, "project+adv", added, n)]
        if ablation:
            for i, (_, left_out) in enumerate(added):
                rows.append(acl_row(directory, f"without {left_out['id']}", added[:i] + added[i + 1 :], n))
    print("## 3. through a router with the secure profile (mutual TLS, the access control per robot certificate)\n")
    head = ["router access control", "session.put live", "declared publisher live", "advanced live", "history on join"]
    table(head, rows)
    for subject, added_rule in adv_rules("r0", "r1"):
        print(f"- {added_rule['id']} ({subject}): {', '.join(added_rule['messages'])} {added_rule['flows'][0]} on")
        print(f"  {', '.join(added_rule['key_exprs'])}")
    print()


def miss_case(directory: Path, lost: int, cache: int, late: bool) -> list[Any]:
    endpoint = local_hub(directory, "router")
    row = Sessions()
    try:
        router = row.open(BusConfig(mode="router", listen=(endpoint,)))
        got: dict[int, float] = {}
        misses: list[int] = []
        pub = adv_pub(row.client(endpoint), status("r0"), cache)

        def arrived(sample: zenoh.Sample) -> None:
            got.setdefault(int(sample.payload.to_bytes()), time.perf_counter())

        sub = adv_sub(row.client(endpoint), status("r0"), arrived, late)
        listener = sub.sample_miss_listener(lambda m: misses.append(m.nb))
        time.sleep(pace.settle_s)
        for i in range(3):
            pub.put(str(i).encode())
        wait_until(lambda: len(got) >= 3, 2.0)
        close(router)
        time.sleep(0.3)
        for i in range(3, 3 + lost):
            pub.put(str(i).encode())
        back = time.perf_counter()
        row.open(BusConfig(mode="router", listen=(endpoint,)))
        wanted = range(3, 3 + lost)
        kept = wanted[-min(cache, lost) :]  # the cache keeps the newest
        wait_until(lambda: all(i in got for i in kept), 4.0)
        time.sleep(pace.quiet_s)  # misses, or anything more
        undeclare(listener)
        undeclare(sub)
        back_again = [i for i in wanted if i in got]
        recovered = f"{len(back_again)}/{lost} ({seq_ranges(back_again) or '-'})"
        when = max((got[i] - back for i in back_again), default=None)
        return [f"{lost} (3..{2 + lost})", cache, "yes" if late else "no", recovered, sum(misses), when]
    finally:
        row.close_all()


def history_answers_again(directory: Path) -> float:
    """After a router restart, how long until a plain queryable (a robot's ``history``) answers a client again."""
    endpoint = local_hub(directory, "router")
    with sessions() as s:
        router = s.open(BusConfig(mode="router", listen=(endpoint,)))
        server, asker = s.client(endpoint), s.client(endpoint)
        key = keys.robot_history(RUN, "r0", "r1")
        queryable = server.declare_queryable(key, lambda q: q.reply(key, b"history"))
        time.sleep(pace.settle_s)
        close(router)
        time.sleep(0.3)
        back = time.perf_counter()
        s.open(BusConfig(mode="router", listen=(endpoint,)))
        while not any(r.ok is not None for r in asker.get(key, timeout=0.2)):
            if time.perf_counter() - back > 10.0:
                raise RuntimeError("the history queryable did not answer within 10 s of the router's restart")
            time.sleep(0.02)
        undeclare(queryable)
        return time.perf_counter() - back


def miss(directory: Path) -> None:
    cases = [(5, 64, True)] if pace.tiny else [(5, 64, False), (5, 64, True), (40, 16, True)]
    rows = [miss_case(directory, *c) for c in cases]
    for r in rows:
        r[-1] = "-" if r[-1] is None else f"{r[-1]:.2f}"
    print("## 4. a router restart while r0 publishes (clients of a router on a Unix socket)\n")
    head = ["lost", "cache", "late-publisher detection", "recovered", "reported missed", "recovered after (s)"]
    table(head, rows)
    again = history_answers_again(directory)
    print(f"The project's history queryable answered again {again:.2f} s after the router was back; the inbox")
    print(f"asks it once a publication has been missing {RECOVER_AFTER_S:.1f} s (RECOVER_AFTER_S), then backs off.\n")


def echo_pair(s: Sessions, endpoint: str, advanced: bool) -> tuple[Any, threading.Event, list[Any]]:
    """Two peers: what the first publishes on r0's status, the second publishes back on r1's;
    returns the first's publisher, the event an echo sets, and the subscribers."""
    a, b = s.peer(endpoint), s.peer(endpoint)
    ping, echo = status("r0"), status("r1")
    block = zenoh.CongestionControl.BLOCK
    ping_pub: Any = adv_pub(a, ping, 1024) if advanced else a.declare_publisher(ping, congestion_control=block)
    echo_pub: Any = adv_pub(b, echo, 1024) if advanced else b.declare_publisher(echo, congestion_control=block)
    back = threading.Event()
    declare: Any = adv_sub if advanced else (lambda session, key, cb: session.declare_subscriber(key, cb))
    subs = [declare(b, ping, lambda m: echo_pub.put(m.payload)), declare(a, echo, lambda _: back.set())]
    time.sleep(pace.settle_s)
    return ping_pub, back, subs


def round_trips(ping_pub: Any, back: threading.Event, size: int, pings: int) -> list[str]:
    payload, rtts = os.urandom(size), []
    cpu = time.process_time()
    for i in range(pings + 10):  # the first 10 warm up
        back.clear()
        started = time.perf_counter()
        ping_pub.put(payload)
        if not back.wait(10.0):
            raise RuntimeError("an echo did not come back within 10 s")
        if i >= 10:
            rtts.append(time.perf_counter() - started)
    cpu = (time.process_time() - cpu) / (pings + 10)
    one_way = sorted(r / 2 * 1e6 for r in rtts)
    return [f"{one_way[len(one_way) // 2]:.0f}", f"{one_way[int(0.9 * len(one_way))]:.0f}", f"{cpu * 1e6:.0f}"]


def overhead(s: Sessions, endpoint: str, pings: int) -> None:
    pairs = {advanced: echo_pair(s, endpoint, advanced) for advanced in (False, True)}
    rows = []
    for size in (300, 4_000, 40_000):
        for advanced, (ping_pub, back, _) in pairs.items():  # plain and advanced in turn, on the same machine load
            rows.append([size, "advanced" if advanced else "plain", *round_trips(ping_pub, back, size, pings)])
    for _, _, subs in pairs.values():
        for sub in subs:
            undeclare(sub)
    print(f"## 6. overhead: {pings} round trips each (peers on a Unix-socket hub, all in this process)\n")
    table(["payload (B)", "pub/sub", "one way p50 (us)", "one way p90 (us)", "CPU per round trip (us)"], rows)


SECTIONS = ("seqs", "history", "acl", "miss", "hostile", "overhead")


def section(name: str, args: argparse.Namespace) -> None:
    """One section, with a hub and sessions of its own, all closed when it ends."""
    started = time.perf_counter()
    with socket_dir() as directory, sessions() as s:
        endpoint = hub(s, directory, "hub")
        if name == "seqs":
            seqs(s, endpoint)
        elif name == "history":
            history(s, endpoint)
        elif name == "acl":
            acl(args.ablation)
        elif name == "miss":
            miss(directory)
        elif name == "hostile":
            hostile(__file__, args.flood, args.size, args.hold_wait, pace.settle_s)
        else:
            overhead(s, endpoint, args.pings)
    print(f"({name}: {time.perf_counter() - started:.1f} s)\n")


def at_once(args: argparse.Namespace) -> None:
    """Every section in a child process of its own, all started at once; their output in order."""
    argv = [sys.executable, __file__, "--pings", str(args.pings), "--flood", str(args.flood), "--size", str(args.size)]
    argv += ["--hold-wait", str(args.hold_wait), *(["--tiny"] if args.tiny else []), "--section-child"]
    in_children([[*argv, *(["--ablation"] if args.ablation else []), "--only", name] for name in args.only])


def main(args: argparse.Namespace) -> None:
    if not args.section_child:
        print(f"eclipse-zenoh {version('eclipse-zenoh')}; uptime: {uptime()}\n", flush=True)
    args.only = args.only or list(SECTIONS)
    if args.parallel:
        at_once(args)
    else:
        for name in args.only:
            section(name, args)
    if not args.section_child:
        print(f"uptime: {uptime()}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tiny", action="store_true", help="a few seconds: --pings 20 --flood 2000 --hold-wait 0")
    parser.add_argument("--pings", type=int, default=500)
    parser.add_argument("--flood", type=int, default=20_000, help="samples the hostile publisher sends")
    parser.add_argument("--size", type=int, default=4_000, help="bytes of each hostile sample")
    parser.add_argument("--hold-wait", type=float, default=15.0, help="s to wait for held samples to be delivered")
    parser.add_argument("--ablation", action="store_true", help="leave each added access-control rule out in turn")
    parser.add_argument("--only", nargs="+", choices=SECTIONS, help="these sections only")
    parser.add_argument(
        "--parallel",
        action="store_true",
        help="the sections at once, a child process each (their figures share the machine)",
    )
    parser.add_argument("--section-child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--hostile-child", choices=("plain", "advanced"), help=argparse.SUPPRESS)
    parser.add_argument("--settle", type=float, default=Pace.settle_s, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.tiny:
        args.pings, args.flood, args.hold_wait = 20, 2_000, 0.0
        pace.settle_s, pace.quiet_s, pace.tiny = 0.25, 0.1, True
    if args.hostile_child:
        print(json.dumps(hostile_child(args.hostile_child, args.flood, args.size, args.hold_wait, args.settle)))
    else:
        main(args)
