"""Hand-written household scenes for the simulator and oracle tests."""

from __future__ import annotations

from ml.domain.scene import Scene
from ml.household import load_household

SIZE = 0.06  # every hand-written object is a 0.06 x 0.06 box around its center


def obj(cls: str, center: tuple[float, float], **attributes: str) -> dict:
    x, y = center
    return {
        "class": cls,
        "bbox": [round(x - SIZE / 2, 4), round(y - SIZE / 2, 4), SIZE, SIZE],
        "attributes": attributes,
    }


def scene(*objects: dict, agent: tuple[float, float] = (0.5, 1.0)) -> Scene:
    data = {"objects": list(objects), "agent": {"x": agent[0], "y": agent[1]}}
    return Scene.from_dict(data, load_household().vocabulary)
