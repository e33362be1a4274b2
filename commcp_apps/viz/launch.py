"""What ``commcp up`` does for Rerun before and after a run.

* ``serve``: one extra child (the gRPC server + web viewer, not the primary) is started
  first; every other process gets ``rerun.mode=connect rerun.target=<its gRPC url>``.
* ``save PATH``: stale parts are removed before, the processes' parts merged after.
* ``connect URL`` / ``off``: nothing to do here.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

from commcp_apps.launcher import ProcSpec, module_argv
from commcp_apps.viz import merge
from commcp_apps.viz.serve import grpc_url, web_url
from commcp_runtime.config import RunConfig

log = logging.getLogger("viz")


def prepare(cfg: RunConfig) -> tuple[RunConfig, list[ProcSpec]]:
    """The config the run's processes get and the extra processes to start first."""
    mode = cfg.rerun.mode
    if mode == "save":
        target = str(Path(cfg.rerun.target).resolve())
        merge.clear_parts(target)
        print(
            f"[up] rerun: each process saves into {merge.parts_dir(target)}/, merged into {target} at the end",
            flush=True,
        )
        return dataclasses.replace(cfg, rerun=dataclasses.replace(cfg.rerun, mode="save", target=target)), []
    if mode != "serve":
        return cfg, []
    grpc_port, web_port = cfg.rerun.grpc_port, cfg.rerun.web_port  # bound by the viewer process itself
    url = grpc_url(grpc_port)
    viewer = ProcSpec(
        "viewer",
        module_argv("commcp_apps.viz.serve", "--grpc-port", str(grpc_port), "--web-port", str(web_port)),
    )
    hold = cfg.rerun.live_warmup_s
    wait = f"; the sim's clock waits {hold:g} s after the first frames while it loads" if hold > 0 else ""
    print(f"[up] rerun: open {web_url(web_port, url)} in a browser (or `rerun {url}`){wait}", flush=True)
    return dataclasses.replace(cfg, rerun=dataclasses.replace(cfg.rerun, mode="connect", target=url)), [viewer]


def finish(cfg: RunConfig) -> None:
    """After every process stopped: merge a ``save`` run's parts."""
    if cfg.rerun.mode != "save":
        return
    start = time.perf_counter()
    out = merge.merge_parts(cfg.rerun.target, cfg.run)
    if out is not None:
        size = out.stat().st_size / 1e6
        print(
            f"[up] rerun: wrote {out} ({size:.1f} MB, merged in {time.perf_counter() - start:.2f} s); "
            f"view it with `rerun {out}`",
            flush=True,
        )
