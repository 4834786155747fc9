"""Oracle semantics: the colour or material a phrase names must agree with the instance's attributes."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from graph.env import Observation
from graph.perception.grounding import LabelGrounder, default_embedder
from graph.perception.oracle import ATTRIBUTE_MISMATCH, OracleSemantics, attribute_agreement, attribute_words


@pytest.fixture(scope="module")
def grounder() -> LabelGrounder:
    return LabelGrounder(default_embedder(), vocabulary=["painting", "sofa", "bed", "wall", "floor"])


def _two_paintings() -> Observation:
    ids = np.full((48, 48), 0, np.int32)  # wall everywhere
    ids[5:20, 5:20] = 1
    ids[5:20, 28:43] = 2
    instances: dict[int, dict[str, Any]] = {
        0: {"category": "wall", "room": "hallway"},
        1: {"category": "painting", "room": "hallway", "attributes": ["red"]},
        2: {"category": "painting", "room": "hallway", "attributes": ["dark green", "framed"]},
    }
    return Observation(rgb=np.zeros((48, 48, 3), np.uint8), instance_ids=ids, instances=instances)


def test_attribute_agreement() -> None:
    obs = _two_paintings()
    words = attribute_words(obs.instances)
    assert words == {"red", "dark", "green", "framed"}
    assert attribute_agreement("green painting", obs.instances[2], words) == 1.0
    assert attribute_agreement("green painting", obs.instances[1], words) == ATTRIBUTE_MISMATCH
    assert attribute_agreement("painting", obs.instances[1], words) == 1.0  # no attribute named
    assert attribute_agreement("green painting", obs.instances[0], words) == 1.0  # nothing to disagree
    # one named word the instance lacks contradicts it, whatever else agrees
    assert attribute_agreement("dark red painting", obs.instances[1], words) == ATTRIBUTE_MISMATCH
    assert attribute_agreement("red framed painting", obs.instances[2], words) == ATTRIBUTE_MISMATCH


def test_detection_and_relevance_follow_the_named_colour(grounder: LabelGrounder) -> None:
    sem = OracleSemantics(grounder, detection_threshold=0.25, min_instance_px=30)
    obs = _two_paintings()
    green = sem.detect(obs, ["green painting"])
    assert [i.mask[10, 35] for i in green] == [True] and len(green) == 1
    both = sem.detect(obs, ["painting"])
    assert len(both) == 2
    rel = sem.relevance(obs, "green painting")
    assert rel.values[10, 35] > rel.values[10, 10]
