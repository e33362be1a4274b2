"""``commcp worker`` (also ``python -m inference_worker``): an inference worker replica and its flags.

The model it serves is the run configuration's ``models.<role>`` (``--role``), read like
every other process reads its configuration: ``--config FILE.toml`` and ``--models.llm.*``
overrides. The flags below are the replica's own: its id and its batching.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

from commcp_runtime.command import Command
from commcp_runtime.config.variants import MODEL_ROLES

# The worker's model flags before it read the run configuration, with the key that replaced each.
RETIRED_FLAGS = {
    "--model": "name",
    "--backend": "backend",
    "--path": "path",
    "--device": "device",
    "--dtype": "dtype",
    "--threads": "threads",
    "--prefix-cache": "prefix_cache",
    "--no-prefix-cache": "prefix_cache",
}


class _Retired(argparse.Action):
    """A retired model flag: exit 2 naming the config key that replaced it."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0 if dest == "no_prefix_cache" else None, help=argparse.SUPPRESS)

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: object, values: object, option_string: str | None = None
    ) -> NoReturn:
        key = RETIRED_FLAGS[option_string or ""]
        parser.error(
            f"{option_string} is gone: the worker serves the run configuration's models.ROLE (--role llm|vlm); "
            f"set --models.ROLE.{key}=... (or [models.ROLE] {key} in --config FILE.toml)"
        )


def add_arguments(worker: argparse.ArgumentParser) -> None:
    worker.add_argument(
        "--role", default="llm", choices=MODEL_ROLES, help="the model served: the configuration's models.<role>"
    )
    worker.add_argument("--replica", default="", help="replica id (default: host-pid)")
    worker.add_argument("--batch-window-ms", type=float, default=5.0, help="batch collection window")
    worker.add_argument("--max-batch", type=int, default=16, help="largest batch (1 turns batching off)")
    worker.add_argument(
        "--max-pending", type=int, default=256, help="queue bound; beyond it queries get an overload error"
    )
    worker.add_argument(
        "--max-pending-each",
        type=int,
        default=0,
        help="one requester's (run and robot's) share of the queue (0: half of --max-pending)",
    )
    for flag in RETIRED_FLAGS:
        worker.add_argument(flag, action=_Retired, dest=flag[2:].replace("-", "_"))


@dataclass(frozen=True)
class WorkerOptions:
    """The replica's own settings (its flags): id and batching."""

    replica: str = ""  # "": host-pid
    batch_window_ms: float = 5.0
    max_batch: int = 16
    max_pending: int = 256
    max_pending_each: int = 0  # 0: half of max_pending

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> WorkerOptions:
        return cls(args.replica, args.batch_window_ms, args.max_batch, args.max_pending, args.max_pending_each)


COMMAND = Command(
    "worker",
    "run an inference worker replica (LLM / VLM token probabilities)",
    "inference_worker.server:main",
    add_arguments,
    sections=("models", "bus"),  # the model: models.<role> of the run configuration
)
