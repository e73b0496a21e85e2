"""Import of object boxes from COCO JSON (what most labeling and detection tools export).

    {"images": [{"id": 1, "file_name": "kitchen.png", "width": 640, "height": 480}],
     "categories": [{"id": 3, "name": "cup"}],
     "annotations": [{"image_id": 1, "category_id": 3, "bbox": [64, 240, 51, 58],
                      "attributes": {"content": "water"}}]}

Each image becomes a scene (split `pool` unless told otherwise, source `coco`); boxes are in
pixels and are normalized by the image's size; `attributes` (CVAT writes them) are checked
against the class's. A category that is not a scene class, a box outside its image, a second
box of a class in one image, or an image without its size is rejected with its element
(`annotations[17]`, `images[3]`) and the reason; everything else is imported. Re-importing
the same file updates the scenes (their id is `coco:<file_name>`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from app.config import Settings
from app.db import Database
from app.storage.domain import current_domain
from app.storage.errors import InvalidInput
from app.storage.import_images import resolve_inside, store_image_file
from app.storage.scenes import check_split, validate_scene
from app.storage.transfer import ImportReport, Rejected, SceneRow, apply_row
from ml.domain.errors import SceneError

# COCO tools round boxes to whole pixels: up to one pixel past the edge is the edge.
EDGE_PIXELS = 1.0

MAX_FILE_NAME = 190


def _positive_number(value: Any) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value > 0
    )


def _box(raw: Any, width: float, height: float) -> list[float]:
    """A pixel box [x, y, w, h] as a normalized one; InvalidInput if it is not in the image."""
    if (
        not isinstance(raw, list)
        or len(raw) != 4
        or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in raw
        )
    ):
        raise InvalidInput("bbox", f"must be [x, y, width, height] in pixels, got {raw!r}")
    x, y, w, h = (float(v) for v in raw)
    if w <= 0 or h <= 0:
        raise InvalidInput("bbox", f"width and height must be > 0, got {w} x {h}")
    if (
        x < -EDGE_PIXELS
        or y < -EDGE_PIXELS
        or x + w > width + EDGE_PIXELS
        or y + h > height + EDGE_PIXELS
    ):
        raise InvalidInput("bbox", f"{raw} lies outside its {width:g} x {height:g} image")
    x0, y0 = max(x, 0.0), max(y, 0.0)
    x1, y1 = min(x + w, width), min(y + h, height)
    return [x0 / width, y0 / height, (x1 - x0) / width, (y1 - y0) / height]


def import_coco(
    database: Database,
    settings: Settings,
    data: Any,
    *,
    split: str = "pool",
    images_dir: Path | None = None,
    trusted_images: bool = False,
) -> ImportReport:
    """Import the scenes of a COCO file (see the module docstring)."""
    check_split(split)
    if not isinstance(data, dict):
        raise InvalidInput("", "a COCO file is a JSON object with images, annotations, categories")
    for key in ("images", "annotations", "categories"):
        if not isinstance(data.get(key), list):
            raise InvalidInput(key, "missing or not a list")
    report = ImportReport()
    with database.transaction(readonly=True) as session:
        domain = current_domain(session)
    classes = domain.vocabulary.class_names
    categories: dict[Any, str] = {}
    for i, category in enumerate(data["categories"]):
        if (
            isinstance(category, dict)
            and "id" in category
            and isinstance(category.get("name"), str)
        ):
            categories[category["id"]] = category["name"]
        else:
            report.rejected.append(Rejected(f"categories[{i}]", "needs an id and a name"))

    images: dict[Any, tuple[int, dict]] = {}
    for i, image in enumerate(data["images"]):
        if not isinstance(image, dict) or "id" not in image:
            report.rejected.append(Rejected(f"images[{i}]", "needs an id"))
        elif not isinstance(image.get("file_name"), str) or not image["file_name"]:
            report.rejected.append(Rejected(f"images[{i}]", "needs a file_name"))
        elif len(image["file_name"]) > MAX_FILE_NAME:
            # It becomes the scene's external id `coco:<file_name>` (a 200-character column).
            report.rejected.append(
                Rejected(f"images[{i}]", f"file_name longer than {MAX_FILE_NAME} characters")
            )
        elif not (_positive_number(image.get("width")) and _positive_number(image.get("height"))):
            report.rejected.append(
                Rejected(f"images[{i}]", "needs its width and height in pixels (> 0)")
            )
        elif image["id"] in images:
            report.rejected.append(Rejected(f"images[{i}]", f"duplicate image id {image['id']!r}"))
        else:
            images[image["id"]] = (i, image)

    objects: dict[Any, list[dict]] = {key: [] for key in images}
    for j, annotation in enumerate(data["annotations"]):
        where = f"annotations[{j}]"
        if not isinstance(annotation, dict):
            report.rejected.append(Rejected(where, "an annotation is an object"))
            continue
        if annotation.get("image_id") not in images:
            report.rejected.append(
                Rejected(where, f"image_id {annotation.get('image_id')!r} is not among the images")
            )
            continue
        name = categories.get(annotation.get("category_id"))
        if name not in classes:
            shown = repr(name) if name else f"id {annotation.get('category_id')!r}"
            report.rejected.append(
                Rejected(
                    where, f"category {shown} is not a scene class; allowed: {', '.join(classes)}"
                )
            )
            continue
        image = images[annotation["image_id"]][1]
        try:
            bbox = _box(annotation.get("bbox"), float(image["width"]), float(image["height"]))
            obj = {"class": name, "bbox": bbox, "attributes": annotation.get("attributes") or {}}
            validate_scene(domain, [obj])
        except InvalidInput as exc:
            report.rejected.append(Rejected(where, f"{exc.path}: {exc.problem}"))
            continue
        except SceneError as exc:
            report.rejected.append(Rejected(where, exc.problem))
            continue
        if any(o["class"] == name for o in objects[annotation["image_id"]]):
            report.rejected.append(
                Rejected(
                    where, f"a second {name!r} in {image['file_name']!r}; one object per class"
                )
            )
            continue
        objects[annotation["image_id"]].append(obj)

    rows: list[SceneRow] = []
    for key, (i, image) in images.items():
        stored = None
        if images_dir is not None:
            try:
                source = resolve_inside(image["file_name"], [images_dir])
                stored = store_image_file(settings, source, trusted=trusted_images)
            except ValueError as exc:
                report.rejected.append(Rejected(f"images[{i}]", str(exc)))
                continue
        scene = validate_scene(domain, objects[key]).to_dict()
        rows.append(
            SceneRow(
                line=i,
                external_id=f"coco:{image['file_name']}",
                split=split,
                task=None,
                scene=scene,
                choices=None,
                plan=None,
                source="coco",
                name=Path(image["file_name"]).name,
                annotator="",
                comment="",
                image=stored,
                image_file=settings.data_dir / stored[0] if stored else None,
            )
        )
    with database.transaction() as session:
        for row in rows:
            apply_row(session, domain, row, report)
    return report
