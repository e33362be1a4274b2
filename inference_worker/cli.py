"""``commcp worker`` (also ``python -m inference_worker``): an inference worker replica and its flags."""

from __future__ import annotations

import argparse

from commcp_runtime.command import Command


def add_arguments(worker: argparse.ArgumentParser) -> None:
    worker.add_argument("--model", default="oracle", help="model name served (key infer/<model>/...)")
    worker.add_argument("--backend", default="oracle", help="oracle | transformers")
    worker.add_argument("--path", default="", help="model directory or GGUF file (transformers)")
    worker.add_argument(
        "--device", default="auto", help="transformers: auto (CUDA when present, else CPU), cpu, cuda, cuda:N"
    )
    worker.add_argument(
        "--dtype",
        default="float32",
        choices=("float32", "bfloat16", "float16"),
        help="transformers: weight dtype (bfloat16 / float16 on a GPU)",
    )
    worker.add_argument(
        "--prefix-cache",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="transformers, text models: reuse the KV cache of prompts' shared token prefix for choice",
    )
    worker.add_argument(
        "--threads",
        type=int,
        default=0,
        help="transformers: torch threads (0: $OMP_NUM_THREADS, else the cores less one)",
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


COMMAND = Command(
    "worker",
    "run an inference worker replica (LLM / VLM token probabilities)",
    "inference_worker.server:main",
    add_arguments,
    sections=("bus",),  # the model comes from the flags above
)
