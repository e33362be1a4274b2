"""Image prompts through vLLM's multimodal input, on a tiny random Idefics3 (SmolVLM's
architecture, built offline), against the transformers backend on the same directory.

Needs the ``vllm`` extra (docs/vllm.md), like test_vllm_backend.py: skipped in the default
install, run by ``bash scripts/test_vllm.sh``. Idefics3's vLLM module and its Hugging Face
processor (the PIL image processor) import without torchvision, which this CPU build lacks.
"""

from __future__ import annotations

import importlib.util
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from inference_worker.backends.base import Backend, ChoiceItem, GenerateItem, create_backend

pytestmark = [
    pytest.mark.skipif(importlib.util.find_spec("vllm") is None, reason="needs the vllm extra (docs/vllm.md)"),
    pytest.mark.slow,
]

LETTERS = ("A", "B", "C", "D")
QUESTION = (
    "Question: where is the sofa?\nA. kitchen\nB. bedroom\nC. office\nD. hallway\nAnswer with the option's letter."
)
AGREE = 1e-4  # the probe on this model: equal to the printed digits (float32 on both sides)


def frame(seed: int, shape: tuple[int, int] = (120, 160)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (*shape, 3), dtype=np.uint8)


def items() -> list[ChoiceItem]:
    return [
        ChoiceItem(messages=(("user", QUESTION),), options=LETTERS, image=frame(0)),
        ChoiceItem(messages=(("user", QUESTION),), options=LETTERS, image=frame(1, (240, 320))),
        ChoiceItem(messages=(("user", "No image with this one. Answer Yes or No."),), options=("Yes", "No")),
        ChoiceItem(
            messages=(("system", "You should only output one letter."), ("user", QUESTION)),
            options=LETTERS,
            image=np.zeros((32, 32, 3), dtype=np.uint8),
        ),
    ]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests.tiny_vlm import build_tiny_idefics3

    return build_tiny_idefics3(tmp_path_factory.mktemp("tiny-idefics3") / "model", hidden=64)


@pytest.fixture(scope="module")
def engine(tiny: Path) -> Iterator[Backend]:
    state = tempfile.mkdtemp(prefix="vllm-img-")  # short: the sockets stay under it
    backend = create_backend("vllm", model=str(tiny), device="cpu", state_dir=state, max_model_len=512)
    yield backend
    backend.close()  # type: ignore[attr-defined]


def test_image_prompts_agree_with_transformers(engine: Backend, tiny: Path) -> None:
    assert engine.vision is True  # type: ignore[attr-defined]
    served = engine.choice_batch(items())
    reference = create_backend("transformers", model=str(tiny), device="cpu").choice_batch(items())
    diff = max(float(np.abs(np.subtract(a, b)).max()) for a, b in zip(served, reference, strict=True))
    print(f"vllm vs transformers on {len(reference)} image-text prompts: largest |dp| {diff:.2e}")
    assert diff < AGREE
    for row in served:
        assert sum(row) == pytest.approx(1.0, abs=1e-9)


def test_the_image_reaches_the_model(engine: Backend) -> None:
    a, b = engine.choice_batch(
        [ChoiceItem(messages=(("user", QUESTION),), options=LETTERS, image=frame(s)) for s in (3, 4)]
    )
    assert np.abs(np.array(a) - np.array(b)).max() > 1e-6


def test_a_mixed_batch_equals_its_items_one_by_one(engine: Backend) -> None:
    batch = items()
    for item, row in zip(batch, engine.choice_batch(batch), strict=True):
        (single,) = engine.choice_batch([item])
        np.testing.assert_allclose(row, single, atol=1e-5)


def test_generation_with_an_image_is_seeded_per_item(engine: Backend) -> None:
    prompt = (("user", "List the objects you observe."),)
    batch = [
        GenerateItem(messages=prompt, max_new_tokens=8, temperature=0.9, seed=s, image=frame(5)) for s in (1, 2, 1)
    ]
    one, _two, again = engine.generate_batch(batch)
    assert one == again
    (alone,) = engine.generate_batch([batch[0]])
    assert alone == one
