"""The workers a launcher starts read the run's ``models.*`` as every process reads its
configuration: the model a worker serves is the run's, key for key."""

from __future__ import annotations

import pytest

from commcp_apps.cli import build_parser
from commcp_apps.launcher import ServedModel, worker_argv
from commcp_apps.up import up_config, worker_specs
from commcp_runtime.command import config_from_args, split_overrides
from commcp_runtime.config import ModelConfig, OracleModel, RunConfig, TransformersModel, load_config
from commcp_runtime.errors import ConfigError


def served(argv: list[str]) -> ModelConfig:
    """The model a ``... commcp_apps worker ...`` command line serves, read as the worker reads it."""
    args, rest = build_parser().parse_known_args(argv[argv.index("worker") :])
    return config_from_args(args, split_overrides(rest)).models.role(args.role)


def test_commcp_up_overrides_reach_the_worker() -> None:
    argv = ["up", "--models.llm.backend=transformers", "--models.llm.name=smollm2",
            "--models.llm.threads=1", "--models.llm.prefix_cache=false",
            "--models.vlm.backend=transformers", "--models.vlm.threads=3"]  # fmt: skip
    args, rest = build_parser().parse_known_args(argv)
    cfg = up_config(args, split_overrides(rest))
    wait = "--bus.connect_timeout_s=5"
    specs = {spec.name: spec.argv for spec in worker_specs(cfg, "unixsock-stream//tmp/x.sock", wait)}
    llm = served(specs["worker-smollm2"])
    assert llm == cfg.models.llm and isinstance(llm, TransformersModel)
    assert (llm.threads, llm.prefix_cache) == (1, False)
    vlm = served(next(a for name, a in specs.items() if name != "worker-smollm2"))
    assert vlm == cfg.models.vlm and isinstance(vlm, TransformersModel) and (vlm.threads, vlm.prefix_cache) == (3, True)


def test_a_worker_of_the_default_run_serves_the_default_model() -> None:
    for role in ("llm", "vlm"):
        argv = worker_argv(ServedModel(RunConfig(), role), "r-0")
        assert served(argv) == OracleModel() and "--models.llm.threads=0" not in argv
    with pytest.raises(ConfigError, match=r"models\.\*\.threads"):
        TransformersModel(threads=-1)


def test_the_workers_a_run_starts_get_its_device_and_dtype() -> None:
    gpu = ["models.vlm.name=smolvlm", "models.vlm.backend=transformers", "models.vlm.path=/m"]
    cfg = load_config(None, [*gpu, "models.vlm.device=cuda:1", "models.vlm.dtype=bfloat16"])
    model = served(worker_argv(ServedModel(cfg, "vlm"), "r-0"))
    assert isinstance(model, TransformersModel) and (model.device, model.dtype, model.path) == (
        "cuda:1",
        "bfloat16",
        "/m",
    )
    assert model.backend_options() == {
        "model": "/m", "name": "smolvlm", "device": "cuda:1", "dtype": "bfloat16", "prefix_cache": True, "threads": 0,
    }  # fmt: skip
    with pytest.raises(ConfigError, match=r"models\.\*\.device"):
        load_config(None, [*gpu, "models.vlm.device=gpu"])
    with pytest.raises(ConfigError, match=r"models\.\*\.dtype"):
        load_config(None, [*gpu, "models.vlm.dtype=int8"])


def test_the_oracle_has_no_transformers_keys() -> None:
    with pytest.raises(ConfigError, match=r"models\.llm\.threads: not a key of models\.llm\.backend = 'oracle'"):
        load_config(None, ["models.llm.threads=2"])
    assert OracleModel(name="oracle-llm-weak", path="p.json").backend_options() == {
        "name": "oracle-llm-weak",
        "path": "p.json",
    }


@pytest.mark.parametrize("flag", ["--backend", "--model", "--threads", "--no-prefix-cache"])
def test_the_retired_model_flags_name_the_key_that_replaced_them(flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    value = [] if flag == "--no-prefix-cache" else ["x"]
    with pytest.raises(SystemExit) as stopped:
        build_parser().parse_known_args(["worker", flag, *value])
    assert stopped.value.code == 2
    assert "--models.ROLE." in capsys.readouterr().err
