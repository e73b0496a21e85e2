"""The seeded scene generator and the PNG rendering of scenes."""

from __future__ import annotations

import io

import numpy as np
import pytest
from household_scenes import obj, scene
from PIL import Image

from ml.domain.scene import Scene
from ml.household import load_household
from ml.household.generator import ROUTES, GeneratorConfig, generate
from ml.household.oracle import MIN_MARGIN, annotate
from ml.household.render import AGENT_COLOR, CLASS_COLORS, IMAGE_SIZE, caption, render_png
from ml.household.simulator import execute, is_feasible

DOMAIN = load_household()


def test_same_seed_same_scene_other_seed_other_scene() -> None:
    task = DOMAIN.task("make_tea")
    a, label_a = generate(task, np.random.default_rng(7))
    b, label_b = generate(task, np.random.default_rng(7))
    c, _ = generate(task, np.random.default_rng(8))
    assert a.to_dict() == b.to_dict() and label_a == label_b
    assert a.to_dict() != c.to_dict()


@pytest.mark.parametrize("task_name", DOMAIN.task_names)
def test_generated_scenes_are_valid_labeled_and_kept(task_name: str) -> None:
    task = DOMAIN.task(task_name)
    rng = np.random.default_rng(task.index)
    for i in range(30):
        feasible = i % 3 != 0
        s, label = generate(task, rng, feasible=feasible)
        # What the generator writes is a valid scene (schema, bbox inside, one per class).
        assert Scene.from_dict(s.to_dict(), DOMAIN.vocabulary) == s
        assert is_feasible(task_name, s) == feasible == label.feasible
        assert label.margin >= MIN_MARGIN
        assert annotate(task, s) == label
        assert execute(task_name, s, label.plan).success
        needed = {o for o in ROUTES[task_name] if o in DOMAIN.vocabulary.class_names}
        if feasible:
            assert needed <= {o.cls for o in s.objects}


def test_scenes_vary_the_agent_start_and_the_object_count() -> None:
    rng = np.random.default_rng(0)
    scenes = [generate(DOMAIN.task("pour_water"), rng)[0] for _ in range(200)]
    default = sum(s.agent == (0.5, 1.0) for s in scenes) / len(scenes)
    assert 0.15 < default < 0.5  # sometimes the default position, more often elsewhere
    counts = {len(s.objects) for s in scenes}
    assert min(counts) <= 3 and max(counts) >= 6  # distractors come and go


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("p_near", 1.5, "GeneratorConfig.p_near must be in \\[0, 1\\], got 1.5"),
        ("buffer", 0.01, "GeneratorConfig.buffer must be >= MIN_MARGIN"),
        ("p_other_source_absent", 0.9, "p_other_source_usable \\+ _absent must be <= 1"),
    ],
)
def test_generator_config_rejects_bad_values(field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        GeneratorConfig(**{field: value})


def test_an_unknown_task_is_refused_by_name() -> None:
    from ml.household.generator import draw_scene

    with pytest.raises(ValueError, match="unknown task 'fly'; allowed: pour_cup_into_bowl"):
        draw_scene("fly", np.random.default_rng(0), feasible=True)


# -- rendering -----------------------------------------------------------------------------

PICTURE = scene(
    obj("cup", (0.2, 0.3), content="water"),
    obj("pot", (0.7, 0.6), content="water", temperature="hot"),
    agent=(0.5, 0.8),
)


def test_render_is_deterministic_and_sized() -> None:
    data = render_png(PICTURE)
    assert data == render_png(PICTURE)
    image = Image.open(io.BytesIO(data))
    assert image.format == "PNG" and image.size == IMAGE_SIZE


def test_render_draws_the_boxes_and_the_agent() -> None:
    image = Image.open(io.BytesIO(render_png(PICTURE))).convert("RGB")
    width, height = image.size
    assert image.getpixel((round(0.5 * width), round(0.8 * height))) == AGENT_COLOR
    # The cup's box: its left edge at x = 0.17 (box 0.06 wide around 0.2), mid-height.
    left = round(0.17 * width)
    assert image.getpixel((left + 1, round(0.31 * height))) == CLASS_COLORS["cup"]
    empty = render_png(scene(agent=(0.5, 0.8)))
    assert empty != render_png(PICTURE)


def test_render_writes_the_file(tmp_path) -> None:
    path = tmp_path / "scene.png"
    data = render_png(PICTURE, path)
    assert path.read_bytes() == data


def test_captions_name_the_class_and_its_states() -> None:
    assert caption("pot", {"content": "water", "temperature": "hot"}) == "pot: water, hot"
    assert caption("eraser", {}) == "eraser"
