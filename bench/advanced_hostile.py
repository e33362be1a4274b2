"""Section 5 of bench/bench_advanced.py: what a hostile publisher on a robot's key can make a
subscriber hold. It publishes with forged source info (Zenoh's ``put`` takes any
``SourceInfo``): sequence number 0, then 2 onwards, so an advanced subscriber sees a gap;
and it declares the cache queryable and liveliness token an advanced publisher would,
holding every query unanswered. Each subscriber (plain, advanced) runs in a child process
of its own, so that the RSS growth is its own."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Any

import zenoh

from bench.advanced_zenoh import adv_sub, hub, sessions, status, table, undeclare, wait_until
from commcp_apps.launcher import socket_dir


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def hostile_child(kind: str, flood: int, size: int, hold_wait: float, settle_s: float) -> dict[str, Any]:
    """One subscriber (``advanced`` or ``plain``) on r0's status, and a peer that publishes
    there with forged source info: sn 0, then sn 2.. (sn 1 never comes), its cache
    queryable holding every query unanswered."""
    with socket_dir() as directory, sessions() as s:
        endpoint = hub(s, directory, "hub")
        got: list[float] = []
        misses: list[int] = []
        victim = s.peer(endpoint)
        if kind == "advanced":
            sub: Any = adv_sub(victim, status("r0"), lambda _: got.append(time.perf_counter()))
            listener = sub.sample_miss_listener(lambda m: misses.append(m.nb))
        else:
            sub = victim.declare_subscriber(status("r0"), lambda _: got.append(time.perf_counter()))
        hostile = s.peer(endpoint)
        pub = hostile.declare_publisher(status("r0"), congestion_control=zenoh.CongestionControl.BLOCK)
        cache_key = f"{status('r0')}/@adv/pub/{pub.id.zid}/{pub.id.eid}/_"
        held: list[zenoh.Query] = []
        queryable = hostile.declare_queryable(cache_key, held.append)
        token = hostile.liveliness().declare_token(cache_key)
        try:
            time.sleep(settle_s)
            payload = bytes(size)
            pub.put(payload, source_info=zenoh.SourceInfo(pub.id, 0))
            wait_until(lambda: bool(got), 2.0)
            base, started = rss_mb(), time.perf_counter()
            for sn in range(2, flood + 2):
                pub.put(payload, source_info=zenoh.SourceInfo(pub.id, sn))
            time.sleep(1.0)
            at_1s, missed_1s, grown = len(got) - 1, sum(misses), rss_mb() - base
            released = wait_until(lambda: len(got) > flood, hold_wait)
            release = got[-1] - started if released else None
        finally:
            held.clear()
        undeclare(queryable)
        undeclare(token)
        if kind == "advanced":
            undeclare(listener)
        undeclare(sub)
        return {"delivered_1s": at_1s, "missed_1s": missed_1s, "rss_mb": grown, "released_s": release}


def hostile(script: str, flood: int, size: int, hold_wait: float, settle_s: float) -> None:
    """Both subscribers at once, each in a child process of its own (``script --hostile-child``,
    so that its RSS is its own)."""
    children = {}
    try:
        for kind in ("plain", "advanced"):
            argv = [script, "--hostile-child", kind, "--flood", str(flood), "--size", str(size)]
            argv += ["--hold-wait", str(hold_wait), "--settle", str(settle_s)]
            children[kind] = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, text=True)
        rows = []
        for kind, child in children.items():
            out, _ = child.communicate(timeout=60 + hold_wait)
            if child.returncode != 0:
                raise RuntimeError(f"the {kind} subscriber's child process exited with code {child.returncode}")
            got = json.loads(out.strip().splitlines()[-1])
            release = "-" if got["released_s"] is None else f"{got['released_s']:.1f}"
            rss = f"{got['rss_mb']:.1f}"
            rows.append([kind, f"{flood} x {size} B", got["delivered_1s"], got["missed_1s"], rss, release])
    finally:
        for child in children.values():
            if child.poll() is None:
                child.kill()
                child.wait()
    print("## 5. a hostile publisher on r0's key: forged source info, a gap, a cache that never answers\n")
    head = ["subscriber", "flood", "delivered 1 s after", "reported missed", "RSS growth (MB)", "all delivered (s)"]
    table(head, rows)
