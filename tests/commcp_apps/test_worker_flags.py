"""``commcp up`` passes the transformers worker's --threads / --[no-]prefix-cache flags on."""

from __future__ import annotations

import argparse

import pytest

from commcp_apps.cli import build_parser
from commcp_apps.launcher import worker_argv
from commcp_apps.up import up_config, worker_specs
from commcp_runtime.command import split_overrides
from commcp_runtime.config import ModelConfig
from commcp_runtime.errors import ConfigError
from inference_worker.cli import add_arguments


def _worker_args(argv: list[str]) -> argparse.Namespace:
    """``argv`` (a ``commcp_apps worker ...`` command line) parsed by the worker's own parser."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    parser.add_argument("--connect", action="append")
    parser.add_argument("--listen", action="append")
    parser.add_argument("--connect-timeout-s")
    start = argv.index("worker") + 1
    return parser.parse_args(argv[start:])


def test_commcp_up_overrides_reach_the_worker_command_line() -> None:
    argv = ["up", "--models.llm.backend=transformers", "--models.llm.name=smollm2",
            "--models.llm.threads=1", "--models.llm.prefix_cache=false",
            "--models.vlm.threads=3"]  # fmt: skip
    args, rest = build_parser().parse_known_args(argv)
    cfg = up_config(args, split_overrides(rest))
    specs = {spec.name: spec.argv for spec in worker_specs(cfg, "unixsock-stream//tmp/x.sock", "--connect-timeout-s=5")}
    llm = _worker_args(specs["worker-smollm2"])
    assert (llm.backend, llm.threads, llm.prefix_cache) == ("transformers", 1, False)
    vlm = _worker_args(next(a for name, a in specs.items() if name != "worker-smollm2"))
    assert (vlm.threads, vlm.prefix_cache) == (3, True)


def test_default_models_pass_no_threads_or_prefix_flags() -> None:
    argv = worker_argv(ModelConfig(), "r-0")
    assert "--threads" not in argv and "--no-prefix-cache" not in argv
    assert (_worker_args(argv).threads, _worker_args(argv).prefix_cache) == (0, True)
    with pytest.raises(ConfigError, match=r"models\.\*\.threads"):
        ModelConfig(threads=-1)
