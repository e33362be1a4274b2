"""Child process groups whose output goes to a log file (the bench's episodes and workers)."""

from __future__ import annotations

from typing import TextIO

from commcp_apps.launcher import ChildProcess, ProcSpec, Spawner, Supervisor

__all__ = ["ChildProcess", "ProcessGroup"]


class ProcessGroup(Supervisor):
    """A :class:`~commcp_apps.launcher.Supervisor` writing ``[name] line`` into ``log``.

    :meth:`watch` ends at the primary's exit or at the first child that fails for good
    (after the restarts its policy allows): a bench episode fails as a whole.
    """

    def __init__(self, specs: list[ProcSpec], log: TextIO, spawner: Spawner | None = None) -> None:
        def write(name: str, line: str) -> None:
            log.write(f"[{name}] {line}\n")
            log.flush()

        super().__init__(specs, write, spawner, notify=lambda line: write("supervisor", line))

    async def watch(self) -> str:
        """Wait until the primary exits or any child fails for good; the error ("" when none)."""
        for _ in self.children:
            child = await self.next_exit()
            if child.failed:
                return f"{child.spec.name} exited with code {child.proc.returncode}"
            if child.spec.primary:
                return ""
        return ""

    def failed_early(self) -> str:
        """A child that already failed for good (for long-lived groups such as workers)."""
        failed = self.failed()
        return f"{failed[0].spec.name} exited with code {failed[0].proc.returncode}" if failed else ""
