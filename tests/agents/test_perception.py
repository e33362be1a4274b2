"""VLM perception: the PERCEIVE answer parsed, matched to the instance mask, placed by depth."""

from __future__ import annotations

import asyncio
import dataclasses
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import pytest

from agents import prompts
from agents.perception import Perceiver, Report, parse_reports, perceived_objects
from agents.vision import VisionModel
from commcp_runtime.config import AgentConfig, ModelsConfig, RunConfig, TransformersModel, load_config
from commcp_runtime.errors import ConfigError
from commcp_runtime.geometry import Pose2D, backproject, camera_to_world, intrinsics
from commcp_runtime.household import COLOURS
from commcp_runtime.schema import ChatMessage, ObjectInfo, Observation
from tests.fakes.models import RecordingClient, generate_result

from .helpers import commcp_brain, episode


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("sofa, red\nchair, blue", [("sofa", "red"), ("chair", "blue")]),
        ("1. A red sofa\n2. Two wooden chairs, brown", [("sofa", "red"), ("chair", "brown")]),
        ("sofa, red, chair, blue, lamp, navy", [("sofa", "red"), ("chair", "blue"), ("lamp", "navy")]),
        ("red sofa, blue chair, a table", [("sofa", "red"), ("chair", "blue"), ("table", "")]),
        ("- Couch: grey\n- wall, white\n- TV - black.", [("sofa", "grey"), ("tv", "black")]),
        ("the floor; a bed, white and gray", [("bed", "white")]),
        ("potted plant, green\nbookshelves, dark brown", [("potted plant", "green"), ("bookshelf", "brown")]),
        ("\x00?? qq13 %%", []),
        ("", []),
    ],
)
def test_reports_are_parsed(text: str, expected: list[tuple[str, str]]) -> None:
    assert parse_reports(text) == [Report(n, c) for n, c in expected]


H, W = 48, 64
POSE = (1.0, 2.0, 0.3)
CAMERA = {"hfov_deg": 120.0, "height_m": 1.5, "tilt_deg": -30.0}


def frame(truth: tuple[ObjectInfo, ...] = ()) -> Observation:
    """A red segment (id 7, left), a blue one (id 8, right), a dark sliver (id 9, too small)."""
    rgb = np.full((H, W, 3), 200, np.uint8)
    instance = np.zeros((H, W), np.int32)
    rgb[10:40, 5:25], instance[10:40, 5:25] = (180, 45, 40), 7
    rgb[10:40, 35:60], instance[10:40, 35:60] = (50, 75, 170), 8
    rgb[0:1, 0:2], instance[0:1, 0:2] = (20, 20, 20), 9
    depth = np.linspace(2.0, 4.0, W, dtype=np.float32)[None, :].repeat(H, axis=0)
    return Observation(
        run="t", sender="sim", seq=0, sim_time=1.5, robot="r0", step=0, pose=POSE, rgb=rgb, depth=depth,
        instance=instance, visible=truth, marks=(), path_length=0.0, reason="",
    )  # fmt: skip


def geometry() -> tuple[np.ndarray, np.ndarray]:
    k = intrinsics(W, H, CAMERA["hfov_deg"])
    return k, camera_to_world(Pose2D(*POSE), CAMERA["height_m"], CAMERA["tilt_deg"])


def test_reports_take_the_segment_of_the_nearest_colour_each_once() -> None:
    obs, (k, c2w) = frame(), geometry()
    objs = perceived_objects("chair, blue\nsofa, red\nlamp, red\ntable, black", obs, k, c2w)
    assert [(o.instance_id, o.category, o.colour) for o in objs] == [(7, "sofa", "red"), (8, "chair", "blue")]
    only = np.where(obs.instance == 8, obs.depth, 0).astype(np.float32)
    np.testing.assert_allclose(objs[1].position, backproject(only, k, c2w).mean(axis=0), atol=1e-3)
    assert objs[1].pixels == 30 * 25 and objs[1].room == "" and objs[1].state == ""
    assert np.linalg.norm(np.subtract(COLOURS["red"], (180, 45, 40))) < 20  # the premise of the test


def test_an_unknown_colour_takes_what_is_left_largest_first() -> None:
    obs, (k, c2w) = frame(), geometry()
    objs = perceived_objects("vase, teal\nsofa, red", obs, k, c2w)
    assert [(o.instance_id, o.category) for o in objs] == [(7, "sofa"), (8, "vase")]
    assert perceived_objects("nothing I can name", obs, k, c2w) == []


@dataclass
class PerceivingClient(RecordingClient):
    """Answers PERCEIVE with ``answer``, every choice uniformly; keeps prompts, contexts, images."""

    answer: str = ""
    images: list[Any] = field(default_factory=list)

    async def generate(
        self, messages: tuple[ChatMessage, ...], context: dict[str, Any] | None = None, **kw: Any
    ) -> Any:
        self._keep(messages, context)
        self.images.append(kw.get("image"))
        text = self.answer if messages[-1].content == prompts.PERCEIVE else "an analysis"
        return generate_result(text)


def test_the_brain_prompts_about_what_it_perceived_only() -> None:
    truth = tuple(
        ObjectInfo(instance_id=i, category=c, colour="vermilion", position=(9.0, 9.0, 0.5), room="scullery",
                   state="closed", pixels=600)
        for i, c in ((7, "wardrobe"), (8, "pillow"))
    )  # fmt: skip
    client = PerceivingClient(answer="pillow, red\nbed, blue")
    spec = episode()
    spec = dataclasses.replace(spec, camera=dataclasses.replace(spec.camera, width=W, height=H))
    brain = commcp_brain(cast(Any, client), spec)
    brain.perceiver = Perceiver(VisionModel(cast(Any, client), seed=1))
    obs = frame(truth)
    asyncio.run(brain.think(obs))
    assert client.prompts[0] == prompts.PERCEIVE and client.images[0] is obs.rgb
    assert any("a pillow at" in p and "a bed at" in p for p in client.prompts)
    assert not any("wardrobe" in p or "vermilion" in p or "scullery" in p for p in client.prompts)
    seen = [o for c in client.contexts for o in c.get("visible", [])]
    assert seen and all(o["room"] == "" and o["state"] == "" and o["category"] in ("pillow", "bed") for o in seen)
    assert {o.category for o in brain.detections.best.values()} == {"pillow", "bed"}


def test_perception_is_a_validated_config_key() -> None:
    assert AgentConfig().perception == "sim"
    with pytest.raises(ConfigError, match=r"agent\.perception: sim or vlm"):
        load_config(None, ["agent.perception=camera"])
    with pytest.raises(ConfigError, match=r"agent\.perception: vlm needs a real VLM"):
        load_config(None, ["agent.perception=vlm"])
    real = TransformersModel(name="tiny", path="/x", send_image=True)
    cfg = RunConfig(agent=AgentConfig(perception="vlm"), models=ModelsConfig(vlm=real))
    assert cfg.agent.perception == "vlm"


def test_a_restarted_agent_perceives_its_past_views_again() -> None:
    """Replay (a rejoin) asks PERCEIVE for every past view: the detections come back as they were."""
    spec = episode()
    spec = dataclasses.replace(spec, camera=dataclasses.replace(spec.camera, width=W, height=H))

    def brain(client: PerceivingClient) -> Any:
        b = commcp_brain(cast(Any, client), spec)
        b.perceiver = Perceiver(VisionModel(cast(Any, client), seed=1))
        return b

    lived, relived = PerceivingClient(answer="pillow, red"), PerceivingClient(answer="pillow, red")
    first, second = brain(lived), brain(relived)
    views = [frame(), dataclasses.replace(frame(), step=1, sim_time=3.0)]
    for obs in views:
        asyncio.run(first.think(obs))

    async def past() -> Any:
        for obs in views:
            yield obs

    assert asyncio.run(second.replay(past())) == 2
    assert relived.prompts.count(prompts.PERCEIVE) == 2
    assert second.detections.best == first.detections.best and list(second.detections.best) == [7]
