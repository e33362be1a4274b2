"""Observations without the images no one reads: an agent asks for the RGB and instance
images only when its perception, a model or Rerun reads them (``Action.images``); the sim
then sends depth and the visible list alone, and the episode is the same."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.perception import needs_images
from commcp_runtime.config import load_config
from commcp_runtime.errors import SchemaError
from commcp_runtime.schema import Action, Observation
from tests.commcp_runtime.test_schema import sample


def test_only_readers_of_the_images_ask_for_them() -> None:
    assert not needs_images(load_config(None, []))
    assert needs_images(load_config(None, ["rerun.mode=save", "rerun.target=x.rrd"]))
    assert needs_images(load_config(None, ["models.vlm.send_image=true"]))
    assert needs_images(load_config(None, ["models.llm.send_image=true"]))
    assert Action.__dataclass_fields__["images"].default is True  # an agent that does not say gets them


def test_an_observation_without_images_travels_and_is_smaller() -> None:
    full = sample(Observation)
    bare = full.without_images()
    assert bare.rgb.shape == (0, 0, 3) and bare.instance.shape == (0, 0)
    back = Observation.from_bytes(bare.to_bytes())
    assert back.depth.tobytes() == full.depth.tobytes() and back.visible == full.visible
    assert back.rgb.size == 0 and back.instance.size == 0
    assert len(bare.to_bytes()) < len(full.to_bytes()) - full.rgb.nbytes - full.instance.nbytes + 1024


def test_images_are_both_sent_or_both_left_out() -> None:
    full = sample(Observation)
    with pytest.raises(SchemaError, match="rgb"):
        dataclasses.replace(full, rgb=np.zeros((0, 0, 3), np.uint8))
    with pytest.raises(SchemaError, match="instance"):
        dataclasses.replace(full, instance=np.zeros((0, 0), np.int32))
