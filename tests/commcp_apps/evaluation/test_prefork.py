"""Episode processes forked from the bench's pre-imported server behave like exec'd ones."""

from __future__ import annotations

import asyncio
import io
import os
import signal
import sys

import pytest

from commcp_apps.evaluation.prefork import Prefork
from commcp_apps.launcher import ProcSpec, Supervisor, module_argv
from commcp_runtime.config import RunConfig

ENV = {"OMP_NUM_THREADS": "1"}


def test_accepts_only_runtime_modules_with_the_servers_environment() -> None:
    prefork = Prefork(dict(ENV))
    assert prefork.accepts(ProcSpec("sim", module_argv("commcp_apps", "sim"), env=ENV))
    assert prefork.accepts(ProcSpec("sim", module_argv("commcp_apps", "sim")))
    assert not prefork.accepts(ProcSpec("sim", module_argv("commcp_apps", "sim"), env={"OMP_NUM_THREADS": "4"}))
    assert not prefork.accepts(ProcSpec("other", [sys.executable, "-c", "pass"], env=ENV))
    assert not prefork.accepts(ProcSpec("other", module_argv("inference_worker"), env=ENV))


async def _run_and_stop(log: io.StringIO, endpoint: str) -> tuple[list[int | None], int, int]:
    specs = [
        ProcSpec("help", module_argv("commcp_apps", "--help"), env=ENV),
        ProcSpec("router", module_argv("commcp_apps", "router", "--listen", endpoint), env=ENV),
        ProcSpec("plain", [sys.executable, "-c", "print('exec path')"]),
    ]
    group = Supervisor.logging_to(specs, log, Prefork(dict(ENV)))
    try:
        await group.start()
        helper, router, plain = (c.proc for c in group.children)
        assert await asyncio.wait_for(helper.wait(), 60) == 0
        assert await asyncio.wait_for(plain.wait(), 60) == 0
        assert router.returncode is None
        for _ in range(300):  # stop a started router, not one still in its fork's bootstrap
            if "listening on" in log.getvalue():
                break
            await asyncio.sleep(0.1)
        session = os.getsid(router.pid)  # the forked router leads its own session
    finally:
        await asyncio.wait_for(group.stop(), 30)
    return [c.proc.returncode for c in group.children], session, router.pid


def test_forked_children_log_exit_and_stop_like_execd_ones(endpoint: str) -> None:
    log = io.StringIO()
    codes, session, router_pid = asyncio.run(_run_and_stop(log, endpoint))
    assert session == router_pid and session != os.getsid(0)
    assert codes[0] == 0 and codes[2] == 0
    # SIGINT from stop(): a clean exit (130 or death by SIGINT when it lands before the handlers)
    assert codes[1] in (0, 130, -signal.SIGINT), codes
    text = log.getvalue()
    assert "[help] usage: commcp" in text, text[-2000:]
    assert "[plain] exec path" in text
    with pytest.raises(ProcessLookupError):
        os.kill(router_pid, 0)


def test_the_server_remembers_the_code_version_it_preloaded(monkeypatch: pytest.MonkeyPatch) -> None:
    from commcp_apps.evaluation import records

    monkeypatch.setattr(records, "code_version", lambda: {"git": "abc", "git_dirty": "no"})
    prefork = Prefork(dict(ENV))
    prefork.start()
    assert prefork.code == {"git": "abc", "git_dirty": "no"}
    cfg = RunConfig()
    assert records.make_record(cfg, None, "x", 1.0, prefork.code).provenance.git == "abc"
