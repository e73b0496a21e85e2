"""Draw a scene as a PNG: each object's box with its class name and states, the agent marked.

The benchmark's synthetic scenes get these images so that the annotation UI has something
real to show. Drawing is deterministic: the same scene gives the same bytes.

    from ml.household.render import render_png
    render_png(scene, "scene.png")
"""

from __future__ import annotations

import io
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from ml.domain.scene import Scene

IMAGE_SIZE = (640, 480)  # width, height in pixels; scene coordinates are normalized to it
BACKGROUND = (242, 240, 234)
AGENT_COLOR = (200, 30, 30)

# One color per scene class (canonical order), distinct enough to tell boxes apart.
CLASS_COLORS: dict[str, tuple[int, int, int]] = {
    "cup": (31, 119, 180),
    "pot": (140, 86, 75),
    "water_dispenser": (23, 190, 207),
    "tea_box": (44, 160, 44),
    "bowl": (148, 103, 189),
    "eraser": (227, 119, 194),
    "board": (90, 90, 90),
    "washing_machine": (255, 127, 14),
    "teapot": (188, 189, 34),
    "clothes": (214, 39, 40),
    "closet": (120, 70, 160),
}
_FALLBACK_COLOR = (60, 60, 60)


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    # Pillow's bundled font: the same glyphs on every machine, so the same bytes.
    return ImageFont.load_default(size=size)


def caption(cls: str, attributes: dict[str, str]) -> str:
    """What the box's label says: the class and its states, e.g. `pot: water, hot`."""
    states = ", ".join(attributes.values())
    return f"{cls}: {states}" if states else cls


def _intersection(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> int:
    dx = min(a[2], b[2]) - max(a[0], b[0])
    dy = min(a[3], b[3]) - max(a[1], b[1])
    return dx * dy if dx > 0 and dy > 0 else 0


def render(scene: Scene, size: tuple[int, int] = IMAGE_SIZE) -> Image.Image:
    width, height = size
    image = Image.new("RGB", size, BACKGROUND)
    draw = ImageDraw.Draw(image, "RGBA")
    font = _font(max(10, height // 36))
    # Big boxes first, so small ones (a cup on a table) stay visible on top.
    objects = sorted(scene.objects, key=lambda o: (-o.bbox[2] * o.bbox[3], o.cls))
    boxes = []
    for obj in objects:
        x, y, w, h = obj.bbox
        box = (round(x * width), round(y * height), round((x + w) * width), round((y + h) * height))
        color = CLASS_COLORS.get(obj.cls, _FALLBACK_COLOR)
        draw.rectangle(box, fill=(*color, 40), outline=color, width=3)
        boxes.append((obj, box, color))
    # Labels after every box, so no box hides a label; each takes the first spot around its
    # box that no earlier label covers.
    placed: list[tuple[int, int, int, int]] = []
    for obj, box, color in boxes:
        text = caption(obj.cls, obj.attributes)
        left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
        tw, th = right - left + 6, bottom - top + 6
        spots = [
            (box[0], box[1] - th),  # on the top edge, outside
            (box[0], box[1] + 3),  # inside, at the top
            (box[0], box[3]),  # under the bottom edge
            (box[0], box[3] - th - 3),  # inside, at the bottom
        ]
        best, best_cover = None, None
        for sx, sy in spots:
            sx, sy = min(max(sx, 0), width - tw), min(max(sy, 0), height - th)
            rect = (sx, sy, sx + tw, sy + th)
            cover = sum(_intersection(rect, other) for other in placed)
            if best_cover is None or cover < best_cover:
                best, best_cover = rect, cover
            if cover == 0:
                break
        placed.append(best)  # type: ignore[arg-type]
        draw.rectangle(best, fill=(*color, 225))
        draw.text((best[0] + 3 - left, best[1] + 3 - top), text, fill=(255, 255, 255), font=font)
    ax, ay = round(scene.agent[0] * width), round(scene.agent[1] * height)
    r = max(6, height // 40)
    draw.ellipse((ax - r, ay - r, ax + r, ay + r), fill=AGENT_COLOR, outline=(255, 255, 255))
    draw.line((ax - 2 * r, ay, ax + 2 * r, ay), fill=AGENT_COLOR, width=2)
    draw.line((ax, ay - 2 * r, ax, ay + 2 * r), fill=AGENT_COLOR, width=2)
    label_y = ay - 2 * r - 16 if ay - 2 * r - 16 >= 0 else ay + 2 * r + 2
    draw.text((min(ax + r + 2, width - 40), label_y), "agent", fill=AGENT_COLOR, font=font)
    return image


def render_png(
    scene: Scene, path: str | Path | None = None, size: tuple[int, int] = IMAGE_SIZE
) -> bytes:
    """The scene as PNG bytes; also written to `path` when given."""
    buffer = io.BytesIO()
    # Low compression: the images are simple, and the benchmark renders thousands.
    render(scene, size).save(buffer, format="PNG", compress_level=3)
    data = buffer.getvalue()
    if path is not None:
        Path(path).write_bytes(data)
    return data
