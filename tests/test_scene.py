"""Scene schema, validation messages and the paper's image features."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ml.domain.errors import SceneError
from ml.domain.scene import Scene, image_features, object_feature_dim
from ml.household import load_household

VOCAB = load_household().vocabulary


def scene(*objects, agent=None):
    data = {"objects": list(objects)}
    if agent is not None:
        data["agent"] = agent
    return Scene.from_dict(data, VOCAB)


def test_defaults_fill_attributes_and_agent():
    s = scene({"class": "pot", "bbox": [0.6, 0.4, 0.15, 0.2]})
    assert s.agent == (0.5, 1.0)
    assert s.get("pot").attributes == {"content": "empty", "temperature": "cold"}
    assert s.get("pot").center == pytest.approx((0.675, 0.5))


@pytest.mark.parametrize(
    "obj, path, fragment",
    [
        ({"class": "mug", "bbox": [0, 0, 0.1, 0.1]}, "objects[0].class", "allowed: cup, pot"),
        ({"class": "cup", "bbox": [0.95, 0, 0.1, 0.1]}, "objects[0].bbox", "outside the image"),
        ({"class": "cup", "bbox": [0.1, 0.1, 0, 0.1]}, "objects[0].bbox", "must be > 0"),
        ({"class": "cup", "bbox": [0.1, 0.1, 0.1]}, "objects[0].bbox", "[x, y, w, h]"),
        ({"class": "cup", "bbox": [0.1, math.nan, 0.1, 0.1]}, "objects[0].bbox[1]", "finite"),
        (
            {"class": "cup", "bbox": [0, 0, 0.1, 0.1], "attributes": {"content": "tea"}},
            "objects[0].attributes.content",
            "allowed: empty, water",
        ),
        (
            {"class": "eraser", "bbox": [0, 0, 0.1, 0.1], "attributes": {"door": "open"}},
            "objects[0].attributes.door",
            "allowed: none",
        ),
    ],
)
def test_bad_objects_name_the_field_and_the_allowed_values(obj, path, fragment):
    with pytest.raises(SceneError) as err:
        scene(obj)
    assert err.value.path == path
    assert fragment in str(err.value)


def test_a_second_object_of_a_class_is_refused():
    cup = {"class": "cup", "bbox": [0.1, 0.1, 0.1, 0.1]}
    with pytest.raises(SceneError, match=r"objects\[1\].class: a second 'cup'"):
        scene(cup, cup)


def test_agent_outside_the_image_is_refused():
    with pytest.raises(SceneError, match="agent.y: 1.5 is outside"):
        scene(agent={"x": 0.2, "y": 1.5})


def test_image_features_are_in_canonical_order_and_padded():
    s = scene(
        {"class": "pot", "bbox": [0.6, 0.4, 0.15, 0.2], "attributes": {"temperature": "hot"}},
        {"class": "cup", "bbox": [0.1, 0.5, 0.08, 0.12], "attributes": {"content": "water"}},
        agent={"x": 0.25, "y": 0.75},
    )
    f = image_features(s, VOCAB)
    dim = object_feature_dim(VOCAB)
    assert dim == 11 + 4 + 2 + 2 + 2 + 2 + 4
    assert f.shape == (11 * dim + 2,)
    cup, pot = f[:dim], f[dim : 2 * dim]
    assert cup[0] == 1 and cup[11 + 1] == 1  # class cup, content water
    assert pot[1] == 1 and pot[11 + 0] == 1 and pot[15 + 1] == 1  # pot, empty, hot
    assert np.allclose(cup[-4:], [0.1, 0.5, 0.08, 0.12])
    assert not f[2 * dim : -2].any()  # zero padding
    assert np.allclose(f[-2:], [0.25, 0.75])
