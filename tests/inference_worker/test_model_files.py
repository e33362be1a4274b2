"""Model loading says what it loads in one line and draws no progress bars (issue 32)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from inference_worker.backends.model_files import cache_target, loading_line, quiet_loading
from tests.conftest import ROOT


def test_the_loading_line_names_the_file_its_size_and_the_cache(tmp_path: Path) -> None:
    (tmp_path / "m.gguf").write_bytes(b"\0" * 2_500_000)
    line = loading_line("m", tmp_path, "m.gguf", tmp_path / "cache")
    assert line.startswith(f"loading m from {tmp_path / 'm.gguf'} (2 MB; converting it once into ")
    target = cache_target(tmp_path, "m.gguf", tmp_path / "cache")
    target.mkdir(parents=True)
    (target / "config.json").write_text("{}")
    assert loading_line("m", tmp_path, "m.gguf", tmp_path / "cache").endswith(f"its converted copy {target})")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "model.safetensors").write_bytes(b"\0" * 4_000_000)
    (tmp_path / "d" / "config.json").write_text("{}" * 1000)  # not weights: not counted
    assert loading_line("d", tmp_path / "d", None, None) == f"loading d from {tmp_path / 'd'} (4 MB)"


def test_quiet_loading_silences_the_gguf_conversion_bar(capsys: pytest.CaptureFixture[str]) -> None:
    from transformers import modeling_gguf_pytorch_utils as gguf_utils

    original = getattr(gguf_utils, "tqdm")  # noqa: B009
    with quiet_loading():
        bar = getattr(gguf_utils, "tqdm")  # noqa: B009
        assert list(bar(range(300), desc="Converting and de-quantizing GGUF tensors...")) == list(range(300))
    assert getattr(gguf_utils, "tqdm") is original  # noqa: B009
    assert "Converting" not in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_converting_the_default_gguf_prints_one_loading_line(tmp_path: Path) -> None:
    """A fresh conversion cache: the worker's log gets the loading line and no tqdm bar."""
    code = (
        "from commcp_runtime.process import setup_logging; setup_logging('INFO', 'worker'); "
        "from inference_worker.backends.transformers_backend import TransformersBackend; TransformersBackend()"
    )
    env = {**os.environ, "COMMCP_MODEL_CACHE": str(tmp_path / "cache"), "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "loading SmolLM2" in lines[0] and " MB; converting it once" in lines[0], lines
    assert "Converting and de-quantizing" not in proc.stderr and "\r" not in proc.stderr
