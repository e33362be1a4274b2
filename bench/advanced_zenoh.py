"""What bench/bench_advanced.py builds on: Zenoh sessions opened from the project's
:class:`~commcp_runtime.bus.BusConfig` (multicast scouting off, loopback only), every one
closed on every path; zenoh.ext's advanced publisher and subscriber as the comparison
configures them; the secure profile's router configuration with the rules they need
added; child processes that are stopped on every path."""

from __future__ import annotations

import contextlib
import json
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import zenoh
from zenoh import ext

from commcp_apps.deploy.certs import make_all, router_config
from commcp_apps.launcher import local_hub
from commcp_runtime import keys
from commcp_runtime.bus.opening import clear_stale_socket
from commcp_runtime.config.bus import BusConfig

RUN = "adv"
HEARTBEAT_S = 0.5


class Pace:
    """How long the bench lets declarations reach every session, and which cases it runs."""

    settle_s = 0.5  # for declarations to reach every session
    wait_s = 1.0  # for what may never come (a case measures that it does not)
    quiet_s = 0.3  # after what was awaited came: anything more would show up
    tiny = False


pace = Pace()


def status(rid: str) -> str:
    return keys.robot_topic(RUN, rid, "status")


def undeclare(*handles: Any) -> None:
    """Undeclare Zenoh entities (zenoh's stubs leave ``undeclare`` and ``close`` untyped)."""
    for handle in handles:
        handle.undeclare()


def close(session: Any) -> None:
    session.close()


class Sessions:
    """Opens Zenoh sessions; :meth:`close_all` closes every one still open."""

    def __init__(self) -> None:
        self.opened: list[zenoh.Session] = []

    def open(self, config: BusConfig, admin: bool = False) -> zenoh.Session:
        conf = config.to_zenoh()
        if admin:  # the router's own admin space says which port it bound
            conf.insert_json5("adminspace/enabled", "true")
        if config.mode != "client":
            for endpoint in config.listen:
                clear_stale_socket(endpoint)
        session = zenoh.open(conf)
        self.opened.append(session)
        return session

    def peer(self, hub: str) -> zenoh.Session:
        return self.open(BusConfig(connect=(hub,)))

    def client(self, router: str, zenoh_config: str = "") -> zenoh.Session:
        return self.open(BusConfig(mode="client", connect=(router,), zenoh_config=zenoh_config))

    def close_all(self) -> None:
        for session in reversed(self.opened):
            if not session.is_closed():
                close(session)
        self.opened.clear()


@contextlib.contextmanager
def sessions() -> Iterator[Sessions]:
    opened = Sessions()
    try:
        yield opened
    finally:
        opened.close_all()


def adv_pub(session: zenoh.Session, key: str, cache: int = 64) -> ext.AdvancedPublisher:
    """A publisher as the project would need one: every sample kept (up to ``cache``), its
    sequence numbered, a heartbeat, its presence a liveliness token; congestion blocks."""
    return ext.declare_advanced_publisher(
        session,
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        cache=ext.CacheConfig(max_samples=cache),
        sample_miss_detection=ext.MissDetectionConfig(heartbeat=HEARTBEAT_S, sporadic_heartbeat=None),
        publisher_detection=True,
    )


def adv_sub(
    session: zenoh.Session, key: str, callback: Callable[[zenoh.Sample], Any], late_publishers: bool = True
) -> ext.AdvancedSubscriber[None]:
    """A subscriber that takes the cached history on join (and of publishers that appear
    later, ``late_publishers``) and recovers misses on the publishers' heartbeats."""
    return ext.declare_advanced_subscriber(
        session,
        key,
        callback,
        history=ext.HistoryConfig(detect_late_publishers=late_publishers),
        recovery=ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
    )


def table(head: list[str], rows: list[list[Any]]) -> None:
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        print("| " + " | ".join(str(v) for v in row) + " |")
    print()


def hub(s: Sessions, directory: Path, name: str) -> str:
    endpoint = local_hub(directory, name)
    s.open(BusConfig(listen=(endpoint,)))
    return endpoint


def reached(items: list[Any], n: int) -> bool:
    return len(items) >= n


def wait_until(done: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def router_locator(router: zenoh.Session) -> str:
    """The endpoint a router opened on port 0 listens on (from its admin space)."""
    zid = str(router.info.zid())
    for reply in router.get(f"@/{zid}/router", timeout=5.0):
        if reply.ok is not None:
            return str(json.loads(reply.ok.payload.to_bytes())["locators"][0])
    raise RuntimeError("the router's admin space did not say where it listens")


def rule(name: str, messages: list[str], flows: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": name, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": key_exprs}


def adv_rules(publisher: str, subscriber: str) -> list[tuple[str, dict[str, Any]]]:
    """(subject, rule) pairs the router's access control must add, beyond the project's,
    for ``publisher``'s status to reach ``subscriber`` through an advanced publisher and
    subscriber: each one was found denied in the router's trace log, in turn."""
    p = f"{keys.ROOT}/*/robot"
    own, own_adv = f"{p}/{publisher}/status", f"{p}/{publisher}/status/@adv/**"
    hears, hears_adv = f"{p}/*/status", f"{p}/*/status/@adv/**"
    return [
        (publisher, rule("adv-pub-sees-subscribers", ["declare_subscriber"], ["egress"], [own, own_adv])),
        (publisher, rule("adv-pub-cache", ["declare_queryable", "liveliness_token", "put"], ["ingress"], [own_adv])),
        (publisher, rule("adv-pub-asked", ["query"], ["egress"], [own_adv])),
        (publisher, rule("adv-pub-replies", ["reply"], ["ingress"], [own, own_adv])),
        (
            subscriber,
            rule(
                "adv-sub-asks",
                ["query", "declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                ["ingress"],
                [hears_adv],
            ),
        ),
        (subscriber, rule("adv-sub-hears", ["reply", "put", "liveliness_token"], ["egress"], [hears, hears_adv])),
    ]


def site(directory: Path, name: str, extra: list[tuple[str, dict[str, Any]]]) -> Path:
    """The secure profile's certificates for r0 and r1 (once) and a router configuration
    ``name``: the project's access control plus ``extra`` rules; returns its path."""
    if not (directory / "ca.pem").exists():
        make_all(directory, 2, [], ["tls/127.0.0.1:0"])
    config = router_config(["r0", "r1"], ["tls/127.0.0.1:0"])
    acl = config["access_control"]
    for subject, added in extra:
        acl["rules"].append(added)
        acl["policies"].append({"rules": [added["id"]], "subjects": [subject]})
    path = directory / f"router-{name}.json5"
    path.write_text(json.dumps(config))
    return path


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def in_children(commands: list[list[str]]) -> None:
    """Start every command at once; print their output in order (each must exit 0)."""
    children = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True) for command in commands]
    try:
        for command, child in zip(commands, children, strict=True):
            out, _ = child.communicate(timeout=600)
            print(out, end="", flush=True)
            if child.returncode != 0:
                raise RuntimeError(f"{' '.join(command[1:])} exited with code {child.returncode}")
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait()
