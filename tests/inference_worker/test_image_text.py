"""The transformers backend's image-text path on a tiny random LLaVA-style model (no download)."""

from __future__ import annotations

import asyncio
import importlib.util
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from commcp_runtime.bus import Bus, BusConfig
from commcp_runtime.inference import InferenceClient, chat
from inference_worker.backends.base import Backend, ChoiceItem, GenerateItem, create_backend
from tests.conftest import Children

pytestmark = pytest.mark.skipif(importlib.util.find_spec("torch") is None, reason="needs the worker extras")

LETTERS = ("A", "B", "C", "D")
QUESTION = (
    "Question: where is the sofa?\nA. kitchen\nB. bedroom\nC. office\nD. hallway\nAnswer with the option's letter."
)


def frame(seed: int, shape: tuple[int, int] = (120, 160)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (*shape, 3), dtype=np.uint8)


@pytest.fixture(scope="module", params=["llava", "idefics3"])
def vlm(request: pytest.FixtureRequest, tiny_vlm: Path, tmp_path_factory: pytest.TempPathFactory) -> Backend:
    """The backend on each tiny model family (LLaVA-style; Idefics3, SmolVLM's architecture)."""
    if request.param == "llava":
        directory = tiny_vlm
    else:
        from tests.tiny_vlm import build_tiny_idefics3

        directory = build_tiny_idefics3(tmp_path_factory.mktemp("tiny-idefics3"))
    backend = create_backend("transformers", model=str(directory), device="cpu", name=f"tiny-{request.param}")
    assert type(backend.model).__name__.lower().startswith(request.param)  # type: ignore[attr-defined]
    return backend


def test_the_directory_is_served_as_an_image_text_model(vlm: Backend, tiny_vlm: Path) -> None:
    assert vlm.vision is True  # type: ignore[attr-defined]
    assert sum(f.stat().st_size for f in tiny_vlm.iterdir()) < 5_000_000


def test_choice_with_an_image_batched_equals_one_by_one(vlm: Backend) -> None:
    items = [
        ChoiceItem(messages=(("user", QUESTION),), options=LETTERS, image=frame(0)),
        ChoiceItem(
            messages=(("user", "Are you confident about the view? Answer Yes or No."),),
            options=("Yes", "No"),
            image=frame(1, (240, 320)),
        ),
        ChoiceItem(messages=(("user", "No image with this one. Answer Yes or No."),), options=("Yes", "No")),
        ChoiceItem(
            messages=(("system", "You should only output one letter."), ("user", QUESTION)),
            options=LETTERS,
            image=frame(2),
        ),
    ]
    batched = vlm.choice_batch(items)
    for item, row in zip(items, batched, strict=True):
        assert len(row) == len(item.options) and sum(row) == pytest.approx(1.0, abs=1e-9)
        (single,) = vlm.choice_batch([item])
        np.testing.assert_allclose(row, single, atol=1e-5)


def test_the_image_reaches_the_model(vlm: Backend) -> None:
    a, b = vlm.choice_batch(
        [ChoiceItem(messages=(("user", QUESTION),), options=LETTERS, image=frame(s)) for s in (3, 4)]
    )
    assert np.abs(np.array(a) - np.array(b)).max() > 1e-6


def test_generation_with_an_image_is_seeded_per_item(vlm: Backend) -> None:
    def gen(seed: int, temperature: float, tokens: int) -> GenerateItem:
        prompt = (("user", "Consider the indoor scenario, list all the objects you observe."),)
        return GenerateItem(prompt, max_new_tokens=tokens, temperature=temperature, seed=seed, image=frame(seed))

    items = [gen(0, 0.0, 8), gen(1, 0.9, 20), gen(2, 0.9, 4), gen(1, 0.9, 20)]
    batched = vlm.generate_batch(items)
    assert batched == [vlm.generate_batch([item])[0] for item in items]
    assert batched[1] == batched[3] and batched[1] != batched[2]
    assert all(isinstance(text, str) for text in batched)


def test_half_precision_runs(tiny_vlm: Path) -> None:
    half = create_backend("transformers", model=str(tiny_vlm), device="cpu", dtype="bfloat16")
    (probs,) = half.choice_batch([ChoiceItem(messages=(("user", QUESTION),), options=LETTERS, image=frame(5))])
    assert sum(probs) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.slow  # a worker process over Zenoh: end to end
def test_worker_process_answers_choice_and_generate_with_an_image(
    children: Children, endpoint: str, tiny_vlm: Path
) -> None:
    argv = ("--role", "vlm", "--models.vlm.name=tiny-vlm", "--models.vlm.backend=transformers",
            f"--models.vlm.path={tiny_vlm}", "--models.vlm.device=cpu")  # fmt: skip
    direct = create_backend("transformers", model=str(tiny_vlm), device="cpu")

    async def scenario() -> tuple[float, list[float]]:
        async with await Bus.open(BusConfig(listen=(endpoint,))) as bus:  # the worker connects when loaded
            one_thread = {"OMP_NUM_THREADS": "1"}  # 2 shared cores: torch's own threads would fight
            children.start(
                "-m", "commcp_apps", "worker", *argv, "--replica", "v0", "--connect", endpoint, env=one_thread
            )
            vlm = InferenceClient(bus, "tiny-vlm", run="t", sender="r0", timeout=60)
            await vlm.wait_ready(120)
            await asyncio.sleep(0.2)
            image = frame(6)
            one = await vlm.choice(chat(None, QUESTION), LETTERS, image=image, seed=1)
            assert not one.oracle and one.backend == "transformers"
            expected = direct.choice_batch([ChoiceItem(messages=(("user", QUESTION),), options=LETTERS, image=image)])
            np.testing.assert_allclose([one.probabilities[k] for k in LETTERS], expected[0], atol=1e-5)
            many = await asyncio.gather(  # one event-loop turn: one ChoiceBatch with one image
                *(vlm.choice(chat(None, f"{QUESTION} ({i})"), ("Yes", "No"), image=image, seed=i) for i in range(4))
            )
            assert all(sum(r.probabilities.values()) == pytest.approx(1.0) for r in many)
            prompt = chat(None, "Consider the indoor scenario, list all the objects you observe.")
            text = await vlm.generate(prompt, max_new_tokens=12, temperature=0.7, seed=3, image=image)
            again = await vlm.generate(prompt, max_new_tokens=12, temperature=0.7, seed=3, image=image)
            assert text.text == again.text and not text.oracle
            start = time.perf_counter()
            for i in range(10):
                await vlm.choice(chat(None, QUESTION), LETTERS, image=frame(i), seed=i)
            return (time.perf_counter() - start) / 10, list(one.probabilities.values())

    latency, _ = asyncio.run(scenario())
    print(f"tiny VLM choice round trip with a 160x120 image: {latency * 1000:.1f} ms")
    (proc,) = children.procs
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
