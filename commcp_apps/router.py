"""``commcp router``: a Zenoh router for multi-host deployments.

``--config FILE`` (or ``--zenoh-config FILE``) is a Zenoh JSON5 router configuration: TLS
and mutual TLS, user/password authentication, access control (``commcp deploy acl`` writes
one; docs/security.md). Its ``listen`` / ``connect`` endpoints are used unless ``--listen``
/ ``--connect`` are given; without either, the router listens on ``tcp/127.0.0.1:7447``.

Its own certificate is checked at start (:mod:`commcp_runtime.certcheck`: expired, or not
signed by the CA it trusts: one line, exit 2). A client refused at the TLS handshake (an
expired certificate, one another CA signed) is logged by Zenoh's TLS link, one uncoloured
line per attempt on stderr, e.g. ``WARN ... zenoh_link_tls::unicast: invalid peer
certificate: certificate expired: verification time ... (UNIX), but certificate is not
valid after 1609459200 ...`` (``RUST_LOG`` replaces that filter).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.config.bus import file_endpoints
from commcp_runtime.process import run_async

log = logging.getLogger(__name__)
DEFAULT_LISTEN = ("tcp/127.0.0.1:7447",)


def router_config(args: argparse.Namespace) -> BusConfig:
    """The router's session: the flags' endpoints, else the configuration file's, else the default."""
    path = getattr(args, "zenoh_config", None) or getattr(args, "config", None) or ""
    listen = tuple(args.listen or ()) or (file_endpoints(path, "listen") if path else ()) or DEFAULT_LISTEN
    connect = tuple(args.connect or ()) or (file_endpoints(path, "connect") if path else ())
    return BusConfig(mode="router", listen=listen, connect=connect, zenoh_config=path)


async def serve_router(config: BusConfig) -> int:
    """Route for clients and peers until stopped (SIGINT / SIGTERM)."""
    async with await Bus.open(config) as bus:
        extra = f" with {config.zenoh_config}" if config.zenoh_config else ""
        log.info("router %s listening on %s%s", bus.zid(), ", ".join(config.listen), extra)
        await asyncio.Event().wait()
    return 0


def tls_warnings() -> None:
    """Zenoh's TLS link warnings (why a client's handshake was refused) on stderr, uncoloured."""
    import zenoh

    os.environ.setdefault("NO_COLOR", "1")
    with contextlib.suppress(Exception):  # already set up in this process
        zenoh.init_log_from_env_or("zenoh_link_tls=warn")


def main(args: argparse.Namespace, _overrides: list[str]) -> int:
    config = router_config(args)
    tls_warnings()
    return run_async(lambda: serve_router(config))
