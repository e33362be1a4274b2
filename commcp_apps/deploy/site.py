"""``commcp deploy up MANIFEST --host NAME``: one host's share of a multi-host site.

A site manifest (``deploy/site.toml``) names the run, its robots and configuration, the
router every process connects to, the secure profile's certificate directory, and per
host the processes it runs (``router``, ``sim``, ``worker``, ``r0`` …). ``deploy up``
starts this host's processes under the supervisor of ``commcp up``
(:mod:`commcp_apps.launcher`: restart policies from ``[supervise]``, one prefixed log, Ctrl-C
or SIGTERM stops them all) and returns when the sim host, if it runs here, has ended the
episode; a host without the sim runs until it is stopped.

With ``certs`` set, every process connects in client mode to the router over mutual TLS
with its own certificate (``<certs>/<identity>.json5``) and the router enforces the access
control of ``<certs>/router.json5`` (``commcp deploy certs``).
"""

from __future__ import annotations

import asyncio
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from commcp_apps.launcher import ProcSpec, launch, module_argv
from commcp_apps.up import SMALL_PROCESS_ENV, restart_policy, worker_models
from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.errors import CommCPError
from commcp_runtime.keys import check_chunk


@dataclass(frozen=True)
class Site:
    path: Path
    run: str
    robots: int
    router: str  # the endpoint every process connects to
    config: str  # run configuration (TOML), '' for the defaults
    certs: str  # secure profile directory, '' for none
    overrides: tuple[str, ...]
    hosts: dict[str, tuple[str, ...]]

    @property
    def rids(self) -> list[str]:
        return [f"r{i}" for i in range(self.robots)]

    def zenoh_config(self, identity: str) -> list[str]:
        if not self.certs:
            return []
        return ["--zenoh-config", str(Path(self.certs) / f"{identity}.json5")]


def _need(ok: bool, path: Path, problem: str) -> None:
    if not ok:
        raise CommCPError(f"{path}: {problem}")


def _relative(path: Path, value: str) -> str:
    """A path in the manifest, relative to the manifest's directory."""
    return "" if not value else str((path.parent / value) if not Path(value).is_absolute() else Path(value))


def load_site(path: Path) -> Site:
    """The manifest, checked: one line ``<path>: <problem>`` when it is wrong."""
    try:
        data: dict[str, Any] = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise CommCPError(f"{path}: {exc}") from None
    site, hosts = data.get("site"), data.get("hosts")
    _need(isinstance(site, dict), path, "needs a [site] table")
    _need(isinstance(hosts, dict) and bool(hosts), path, "needs [hosts.<name>] tables")
    assert isinstance(site, dict) and isinstance(hosts, dict)
    run, robots, router = site.get("run", ""), site.get("robots", 0), site.get("router", "")
    _need(isinstance(run, str) and bool(run), path, "site.run: a run id")
    check_chunk(run, "site.run")
    _need(isinstance(robots, int) and 1 <= robots <= 64, path, "site.robots: 1 to 64")
    _need(isinstance(router, str) and "/" in router, path, "site.router: the router's endpoint, e.g. tls/10.0.0.1:7447")
    out = Site(
        path,
        run,
        robots,
        router,
        _relative(path, site.get("config", "")),
        _relative(path, site.get("certs", "")),
        tuple(site.get("overrides", ())),
        {},
    )
    _place(path, hosts, out)
    return out


def _place(path: Path, hosts: dict[str, Any], site: Site) -> None:
    """The ``[hosts.<name>]`` tables into ``site.hosts``: each process on one host (a worker
    on any number of them), and every process placed."""
    known = {"router", "sim", "worker", *site.rids}
    placed: dict[str, str] = {}
    for name, host in hosts.items():
        procs = host.get("processes") if isinstance(host, dict) else None
        _need(
            isinstance(procs, list) and all(isinstance(p, str) for p in procs),
            path,
            f"hosts.{name}.processes: a list of names",
        )
        assert isinstance(procs, list)
        for proc in procs:
            _need(proc in known, path, f"hosts.{name}: unknown process {proc!r} (one of {', '.join(sorted(known))})")
            _need(proc == "worker" or proc not in placed, path, f"{proc} runs on both {placed.get(proc)} and {name}")
            placed[proc] = name
        site.hosts[name] = tuple(procs)
    for proc in ("router", "sim", *site.rids):
        _need(proc in placed, path, f"no host runs {proc}")
    _need("worker" in placed, path, "no host runs a worker")


def run_config(site: Site) -> RunConfig:
    extra = [f"run={site.run}", f"robots.count={site.robots}", *site.overrides]
    return load_config(site.config or None, extra)


def host_specs(site: Site, host: str, cfg: RunConfig) -> list[ProcSpec]:
    """This host's processes, each connecting to the site's router."""
    if host not in site.hosts:
        raise CommCPError(f"{site.path}: no host {host!r} (hosts: {', '.join(site.hosts)})")
    common = [
        *(["--config", site.config] if site.config else []),
        f"--run={site.run}",
        *(f"--{o}" for o in site.overrides),
    ]
    common.append(f"--robots.count={site.robots}")
    client = [
        "--mode",
        "client",
        "--connect",
        site.router,
        f"--bus.connect_timeout_s={max(cfg.bus.connect_timeout_s, 120):g}",
    ]
    specs: list[ProcSpec] = []
    for proc in site.hosts[host]:
        if proc == "router":
            flags = ["--config", str(Path(site.certs) / "router.json5")] if site.certs else ["--listen", site.router]
            specs.append(
                ProcSpec(
                    "router", module_argv("commcp_apps", "router", *flags), restart=restart_policy(cfg, "on-failure")
                )
            )
        elif proc == "sim":
            argv = module_argv("commcp_apps", "sim", *common, *client, *site.zenoh_config("sim"))
            specs.append(ProcSpec("sim", argv, primary=True, env=SMALL_PROCESS_ENV))
        elif proc == "worker":
            specs += _workers(site, host, cfg, [*common, *client])
        else:
            argv = module_argv("commcp_apps", "agent", "--robot", proc, *common, *client, *site.zenoh_config(proc))
            specs.append(ProcSpec(proc, argv, env=SMALL_PROCESS_ENV, restart=restart_policy(cfg, cfg.supervise.agents)))
    return specs


def _workers(site: Site, host: str, cfg: RunConfig, flags: list[str]) -> list[ProcSpec]:
    """One worker per model of the run, reading the run's configuration (``flags``, as the
    host's other processes do) for the model of its role."""
    specs = []
    for served in worker_models(cfg):
        replica = f"--replica={host}-{served.model.backend}"
        argv = module_argv(
            "commcp_apps", "worker", "--role", served.role, *flags, replica, *site.zenoh_config("worker")
        )
        specs.append(ProcSpec(f"worker-{served.model.name}", argv, restart=restart_policy(cfg, cfg.supervise.workers)))
    return specs


def deploy_up(path: Path, host: str, dry_run: bool = False) -> int:
    site = load_site(path)
    cfg = run_config(site)
    specs = host_specs(site, host, cfg)
    if site.certs:
        for spec in specs:
            identity = "worker" if spec.name.startswith("worker") else spec.name
            need = Path(site.certs) / f"{identity}.json5"
            if not need.is_file():
                raise CommCPError(f"{need}: missing (commcp deploy certs --out {site.certs} --robots {site.robots})")
    profile = f"secure profile {site.certs}" if site.certs else "NO security (plain tcp, no access control)"
    names = ", ".join(s.name for s in specs)
    print(f"[deploy] host {host} of {path}: run {site.run}, {names}; router {site.router}; {profile}", flush=True)
    if dry_run:
        for spec in specs:
            print(f"{spec.name}: {' '.join(spec.argv)}")
        return 0
    return asyncio.run(launch(specs))
