"""Live maps in Rerun: a non-blocking logging sink, the default blueprint, the serve entry.

Nothing here imports rerun at module import time; with ``rerun.mode = off`` (the default)
rerun is never imported at all (see :func:`commcp_runtime.viz.sink.open_sink`).
"""

from commcp_runtime.viz.sink import Job, NullSink, RerunSink, Sink, open_sink, part_path

__all__ = ["Job", "NullSink", "RerunSink", "Sink", "open_sink", "part_path"]
