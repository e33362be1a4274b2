"""The supervisor: restart policies, give-ups, stops that are never failures."""

from __future__ import annotations

import asyncio
import io
import sys
from pathlib import Path

import pytest

from commcp_apps.launcher import ON_FAILURE, ProcSpec, RestartPolicy, Supervisor, local_hub
from commcp_runtime.errors import CommCPError

FAST = RestartPolicy(ON_FAILURE, max_restarts=3, backoff_s=0.05, backoff_max_s=0.2)


def counting_child(counter: Path, fail_times: int, code: int = 3) -> list[str]:
    """A child that fails ``fail_times`` times (exit ``code``), then exits 0."""
    script = (
        f"import pathlib,sys; p=pathlib.Path({str(counter)!r}); n=int(p.read_text() or 0) if p.exists() else 0; "
        f"p.write_text(str(n+1)); print('run', n); sys.exit({code} if n < {fail_times} else 0)"
    )
    return [sys.executable, "-c", script]


async def run_until_exit(specs: list[ProcSpec]) -> tuple[Supervisor, list[str]]:
    lines: list[str] = []
    notes: list[str] = []
    sup = Supervisor(specs, lambda name, line: lines.append(f"{name}: {line}"), notify=notes.append)
    await sup.start()
    try:
        await asyncio.wait_for(sup.next_exit(), 30)
    finally:
        await sup.stop()
    return sup, notes + lines


def test_on_failure_restarts_with_backoff_until_it_succeeds(tmp_path: Path) -> None:
    spec = ProcSpec("flaky", counting_child(tmp_path / "n", fail_times=2), restart=FAST)
    sup, out = asyncio.run(run_until_exit([spec]))
    assert sup.restarts() == {"flaky": 2}
    assert [e.action for e in sup.events] == ["restarted", "restarted", "exited"]
    assert [e.code for e in sup.events] == [3, 3, 0]
    assert not sup.failed()
    assert any("restarting in 0.1 s (restart 2 of at most 3 in 60 s)" in line for line in out), out


def test_never_policy_and_exhausted_restarts_are_failures(tmp_path: Path) -> None:
    once = ProcSpec("once", counting_child(tmp_path / "a", fail_times=1))
    sup, _ = asyncio.run(run_until_exit([once]))
    assert sup.restarts() == {} and [c.spec.name for c in sup.failed()] == ["once"]

    stubborn = ProcSpec("stubborn", counting_child(tmp_path / "b", fail_times=99), restart=FAST)
    sup, out = asyncio.run(run_until_exit([stubborn]))
    assert sup.restarts() == {"stubborn": 3}
    assert sup.events[-1].action == "gave-up" and [c.spec.name for c in sup.failed()] == ["stubborn"]
    assert any("not restarted (already restarted 3 times in 60 s)" in line for line in out)


def test_a_child_the_supervisor_stops_is_not_failed_whatever_its_code() -> None:
    # Exits 2 on SIGINT, as an agent whose shutdown raised would.
    script = (
        "import signal,sys,time; signal.signal(signal.SIGINT, lambda *a: sys.exit(2)); "
        "print('up', flush=True); time.sleep(60)"
    )
    spec = ProcSpec("agent", [sys.executable, "-c", script], restart=FAST)

    async def main() -> Supervisor:
        lines: list[str] = []
        sup = Supervisor([spec], lambda name, line: lines.append(line))
        await sup.start()
        for _ in range(100):
            if lines:
                break
            await asyncio.sleep(0.05)
        await asyncio.wait_for(sup.stop(), 30)
        return sup

    sup = asyncio.run(main())
    assert sup.children[0].proc.returncode == 2
    assert not sup.failed() and sup.restarts() == {}
    assert [e.action for e in sup.events] == ["stopped"]


def test_restart_policy_checks_its_values() -> None:
    with pytest.raises(CommCPError, match="never, on-failure"):
        RestartPolicy("always")  # type: ignore[arg-type]
    assert [FAST.delay(n) for n in range(4)] == [0.05, 0.1, 0.2, 0.2]


def test_local_hub_is_a_short_unix_socket(tmp_path: Path) -> None:
    assert local_hub(Path("/tmp/x")) == "unixsock-stream//tmp/x/hub.sock"
    with pytest.raises(CommCPError, match="too long"):
        local_hub(tmp_path / ("d" * 120))


def test_exit_code_2_is_final_even_on_failure(tmp_path: Path) -> None:
    spec = ProcSpec("bad-input", counting_child(tmp_path / "n", fail_times=5, code=2), restart=FAST)
    sup, _ = asyncio.run(run_until_exit([spec]))
    assert sup.restarts() == {} and [c.spec.name for c in sup.failed()] == ["bad-input"]


def test_logging_to_writes_prefixed_lines_and_watch_names_the_failure(tmp_path: Path) -> None:
    """The bench's form: children's and the supervisor's lines in one log; a failure ends the watch."""

    async def main() -> tuple[str, str]:
        log = io.StringIO()
        specs = [
            ProcSpec("fails", counting_child(tmp_path / "f", fail_times=1, code=4)),
            ProcSpec("sleeper", [sys.executable, "-c", "import time; time.sleep(30)"], primary=True),
        ]
        sup = Supervisor.logging_to(specs, log)
        await sup.start()
        try:
            error = await asyncio.wait_for(sup.watch(), 30)
            assert sup.failed_early() == error
        finally:
            await sup.stop()
        return error, log.getvalue()

    error, text = asyncio.run(main())
    assert error == "fails exited with code 4"
    assert "[fails] run 0\n" in text
