"""The scene encoder: a batch encodes as each scene alone, with the cache or without, and
each object's row says what the scene says (present, attribute values, box, centre)."""

from __future__ import annotations

import math

import numpy as np
import torch

from ml.domain.scene import Scene, image_features
from ml.encode.scenes import SceneEncoder, object_row_dim
from ml.household import load_household
from ml.household.generator import generate

DOMAIN = load_household()
VOCAB = DOMAIN.vocabulary
FIELDS = ("image", "objects", "present", "positions", "distances")


def varied_scenes(n: int, seed: int = 0) -> list[Scene]:
    rng = np.random.default_rng(seed)
    tasks = list(DOMAIN.tasks.values())
    return [generate(tasks[i % len(tasks)], rng)[0] for i in range(n)]


def test_a_batch_encodes_as_each_scene_alone_with_or_without_the_cache() -> None:
    scenes = varied_scenes(40)
    scenes += [Scene((), (0.3, 0.9)), scenes[0]]  # an empty scene, a repeat
    batch = SceneEncoder(VOCAB, cache_size=0).encode(scenes)
    cached = SceneEncoder(VOCAB, cache_size=16).encode(scenes)  # refills while encoding
    for i, scene in enumerate(scenes):
        alone = SceneEncoder(VOCAB, cache_size=0).encode([scene])
        for name in FIELDS:
            assert torch.equal(getattr(batch, name)[i], getattr(alone, name)[0]), (i, name)
            assert torch.equal(getattr(cached, name)[i], getattr(alone, name)[0]), (i, name)
        expected = torch.from_numpy(image_features(scene, VOCAB))
        assert torch.equal(batch.image[i], expected), i


def test_an_objects_row_holds_its_values_box_and_centre() -> None:
    scene = Scene.from_dict(
        {
            "objects": [
                {"class": "pot", "bbox": [0.6, 0.4, 0.2, 0.2], "attributes": {"content": "water"}},
                {"class": "cup", "bbox": [0.1, 0.5, 0.1, 0.1]},
            ],
            "agent": {"x": 0.25, "y": 0.75},
        },
        VOCAB,
    )
    encoded = SceneEncoder(VOCAB, cache_size=0).encode([scene])
    slot = {o: i for i, o in enumerate(VOCAB.object_tokens)}
    pot = encoded.objects[0, slot["pot"]]
    assert pot.shape == (object_row_dim(VOCAB),)
    assert pot[0] == 1.0
    offset = 1
    for key, values in VOCAB.feature_groups:
        set_value = {"content": "water", "temperature": "cold"}.get(key)  # cold: the default
        hot = [values[j] for j in range(len(values)) if pot[offset + j] == 1.0]
        assert hot == ([set_value] if set_value else []), key
        offset += len(values)
    assert (
        pot[offset : offset + 6].tolist()
        == torch.tensor([0.6, 0.4, 0.2, 0.2, 0.7, 0.5], dtype=torch.float32).tolist()
    )
    present = encoded.present[0]
    assert present[slot["pot"]] and present[slot["cup"]] and int(present.sum()) == 2
    agent = encoded.positions.shape[1] - 1
    assert encoded.positions[0, agent].tolist() == [0.25, 0.75]
    d = float(encoded.distances[0, slot["pot"], agent])
    assert math.isclose(d, math.hypot(0.7 - 0.25, 0.5 - 0.75), rel_tol=1e-6)
    assert float(encoded.distances[0, slot["bowl"]].abs().sum()) == 0.0  # not in the scene
