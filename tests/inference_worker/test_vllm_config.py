"""The vLLM backend's config kind, its model directory checks and its error without vLLM:
these run in the default install (no vLLM); the engine itself is tested in test_vllm_backend.py."""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import tempfile
from pathlib import Path

import pytest

from commcp_runtime.config import load_config
from commcp_runtime.config.variants import VllmModel
from commcp_runtime.errors import CommCPError, ConfigError
from inference_worker.backends.base import available_backends, create_backend
from inference_worker.backends.vllm_backend import (
    check_not_uniform,
    import_vllm,
    model_directory,
    renormalise,
    sockets_dir,
)
from inference_worker.backends.vllm_model import check_model_dir

HAS_VLLM = importlib.util.find_spec("vllm") is not None


def test_the_kind_holds_its_own_keys() -> None:
    cfg = load_config(None, ["--models.llm.backend=vllm", "--models.llm.block_size=64", "--models.llm.threads=1"])
    model = cfg.models.llm
    assert isinstance(model, VllmModel) and model.backend == "vllm"
    options = model.backend_options()
    assert options["block_size"] == 64 and options["threads"] == 1
    assert options["dtype"] == "float32" and options["prefix_cache"] is True and options["single_process"] == "auto"
    assert "vllm" in available_backends()


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("--models.llm.block_size=100", "block_size"),
        ("--models.llm.device=mps", "device"),
        ("--models.llm.gpu_memory_utilization=1.5", "gpu_memory_utilization"),
        ("--models.llm.single_process=maybe", "single_process"),
    ],
)
def test_bad_values_name_their_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        load_config(None, ["--models.llm.backend=vllm", override])


def test_another_kinds_key_is_refused() -> None:
    with pytest.raises(ConfigError, match="block_size"):
        load_config(None, ["--models.llm.backend=transformers", "--models.llm.block_size=32"])


@pytest.mark.skipif(HAS_VLLM, reason="vLLM is installed here: the missing-vLLM error cannot be seen")
def test_missing_vllm_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(CommCPError, match=r"vLLM is not installed.*\[vllm\]") as caught:
        import_vllm()
    assert "\n" not in str(caught.value)
    good = tmp_path / "model"
    good.mkdir()
    (good / "config.json").write_text(json.dumps({"architectures": ["LlamaForCausalLM"]}))
    with pytest.raises(CommCPError, match="vLLM is not installed"):
        create_backend("vllm", model=str(good), state_dir=str(tmp_path / "state"))


def test_a_missing_directory_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(CommCPError, match=r"no model directory .*commcp models convert") as caught:
        model_directory(str(tmp_path / "nowhere"))
    assert "\n" not in str(caught.value)


def test_a_directory_vllm_would_serve_uniformly_is_refused(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text(json.dumps({"tie_word_embeddings": True}))
    with pytest.raises(CommCPError, match="names no architectures"):
        check_model_dir(tmp_path)
    (tmp_path / "config.json").write_text(
        json.dumps({"architectures": ["LlamaForCausalLM"], "tie_word_embeddings": True})
    )
    torch = pytest.importorskip("torch")
    safetensors_torch = pytest.importorskip("safetensors.torch")
    safetensors_torch.save_file({"lm_head.weight": torch.zeros(2, 2)}, str(tmp_path / "model.safetensors"))
    with pytest.raises(CommCPError, match=r"no model\.embed_tokens\.weight"):
        check_model_dir(tmp_path)


def test_renormalise_and_the_uniform_guard() -> None:
    probs = renormalise([math.log(0.2), math.log(0.1), math.log(0.1)])
    assert sum(probs) == pytest.approx(1.0) and probs == pytest.approx([0.5, 0.25, 0.25])
    check_not_uniform([-1.0, -2.0], 49152, "m")
    with pytest.raises(CommCPError, match="uniform"):
        check_not_uniform([-math.log(49152)] * 4, 49152, "m")


def _bind_socket_in(directory: Path) -> None:
    """Bind a Unix socket where vLLM would put one: the directory, "/", a uuid4."""
    import socket
    import uuid

    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(directory / str(uuid.uuid4())))


def test_sockets_stay_under_a_short_state_dir() -> None:
    state = Path(tempfile.mkdtemp(prefix="s", dir="/tmp"))
    try:
        sockets = sockets_dir(state)
        assert sockets == state / "sockets" and sockets.is_dir()
        _bind_socket_in(sockets)
    finally:
        shutil.rmtree(state)


def test_sockets_of_a_deep_state_dir_go_to_a_short_directory(tmp_path: Path) -> None:
    state = tmp_path / ("d" * 60) / "run" / "vllm"
    with pytest.raises(OSError):  # what the engine would meet there (the CI failure of b89e2ac)
        (state / "sockets").mkdir(parents=True)
        _bind_socket_in(state / "sockets")
    sockets = sockets_dir(state)
    try:
        assert not sockets.is_relative_to(state) and sockets.parent == Path("/tmp")
        _bind_socket_in(sockets)
    finally:
        shutil.rmtree(sockets)


def test_no_short_directory_is_one_line(tmp_path: Path) -> None:
    deep = tmp_path / ("d" * 80)
    deep.mkdir()
    with pytest.raises(CommCPError, match=r"107-byte limit.*state_dir"):
        sockets_dir(deep, fallback=deep)
