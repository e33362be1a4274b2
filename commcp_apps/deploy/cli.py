"""``commcp deploy certs | acl | up``: flags and entry points."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEFAULT_LISTEN = "tls/0.0.0.0:7447"


def add_arguments(deploy: argparse.ArgumentParser) -> None:
    deploy.add_argument("action", choices=("certs", "acl", "up"))
    deploy.add_argument("manifest", nargs="?", help="up: the site manifest (deploy/site.toml)")
    deploy.add_argument(
        "--out", help="certs: directory of the CA, certificates and configs; acl: file (default stdout)"
    )
    deploy.add_argument("--robots", type=int, default=2, help="certs, acl: robots r0..r{N-1} (default 2)")
    deploy.add_argument("--run", default="*", help="acl: one run id (default *: every run)")
    deploy.add_argument(
        "--router-host",
        action="append",
        default=[],
        metavar="NAME",
        help="certs: a name or address of the router (repeatable)",
    )
    deploy.add_argument(
        "--router-listen",
        action="append",
        metavar="ENDPOINT",
        help=f"certs: the router's endpoints (default {DEFAULT_LISTEN})",
    )
    deploy.add_argument("--days", type=int, default=365, help="certs: validity")
    deploy.add_argument("--host", help="up: which host of the manifest this is")
    deploy.add_argument("--dry-run", action="store_true", help="up: print the command lines, start nothing")
    deploy.add_argument("--log-level", default="INFO")


def main(args: argparse.Namespace, _overrides: list[str]) -> int:
    from commcp_runtime.errors import CommCPError

    if args.action == "certs":
        from commcp_apps.deploy.certs import make_all

        if not args.out:
            raise CommCPError("commcp deploy certs needs --out DIR")
        names = make_all(
            Path(args.out), args.robots, args.router_host, args.router_listen or [DEFAULT_LISTEN], args.days
        )
        print(f"{args.out}: CA ca.pem, certificates and Zenoh configurations for {', '.join(names)}")
        return 0
    if args.action == "acl":
        from commcp_apps.deploy.acl import access_control

        text = json.dumps({"access_control": access_control([f"r{i}" for i in range(args.robots)], args.run)}, indent=2)
        if args.out:
            from commcp_runtime.files import write_atomic

            write_atomic(args.out, f"// the router's access control, written by commcp deploy acl\n{text}\n")
        else:
            sys.stdout.write(text + "\n")
        return 0
    from commcp_apps.deploy.site import deploy_up

    if not args.manifest or not args.host:
        raise CommCPError("commcp deploy up needs MANIFEST and --host NAME")
    return deploy_up(Path(args.manifest), args.host, args.dry_run)
