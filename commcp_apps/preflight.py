"""Checks of a run's input files that a launcher can make before it starts any process.

``commcp up`` / ``commcp demo`` start the sim host, workers and agents; a bad scene,
questions or thresholds file would otherwise surface only in a child's log, after the
others have started. :func:`check_run_inputs` reads those files as the children would and
raises the same one-line :class:`~commcp_runtime.errors.CommCPError` ("<path>: <problem>").
"""

from __future__ import annotations

from commcp_runtime.config import RunConfig


def check_run_inputs(cfg: RunConfig) -> None:
    """The scene file and its questions (or a mesh scene's files), and the conformal
    thresholds when the method needs them; cheap (milliseconds: no mesh is read)."""
    from agents.methods import method
    from agents.threshold_files import load_thresholds
    from sim_host.loading import check_inputs

    check_inputs(cfg)
    load_thresholds(cfg, method(cfg.agent.method))
