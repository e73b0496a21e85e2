"""Images an import names: found only inside the folder the import came with, and copied
into the data directory under their content hash (untrusted ones re-encoded by app.uploads)."""

from __future__ import annotations

import hashlib
import os
import secrets
from pathlib import Path

from PIL import Image, UnidentifiedImageError

from app.config import Settings
from app.storage.errors import InvalidInput
from app.uploads import store_image


def resolve_inside(relative: str, roots: list[Path]) -> Path:
    """`relative` under one of `roots`; a path that leaves them (`..`, absolute) is refused."""
    if not isinstance(relative, str) or not relative or "\x00" in relative:
        raise InvalidInput("image", f"must be a relative file path, got {relative!r}")
    if os.path.isabs(relative) or ".." in Path(relative).parts:
        raise InvalidInput("image", f"{relative!r} must be a path inside the import folder")
    for root in roots:
        candidate = (root / relative).resolve()
        if candidate.is_relative_to(root.resolve()) and candidate.is_file():
            return candidate
    raise InvalidInput("image", f"{relative!r} not found next to the imported file")


def store_image_file(settings: Settings, source: Path, *, trusted: bool) -> tuple[str, int, int]:
    """Copy an image into the data directory under its content hash; (path, width, height).

    Untrusted files go through app.uploads (type from the bytes, size limits, re-encoded).
    Trusted ones (the benchmark this service generated) are only checked and copied: re-encoding
    thousands of our own PNGs would add minutes to the first start for nothing.
    """
    data = source.read_bytes()
    if not trusted:
        path, image = store_image(data, settings.images_dir)
        return str(path.relative_to(settings.data_dir)), image.width, image.height
    try:
        with Image.open(source) as image:
            kind, (width, height) = image.format, image.size
    except (UnidentifiedImageError, OSError) as exc:
        raise InvalidInput("image", f"{source.name}: not a readable image ({exc})") from None
    extension = {"PNG": "png", "JPEG": "jpg", "WEBP": "webp"}.get(kind or "")
    if extension is None:
        raise InvalidInput(
            "image", f"{source.name}: {kind} images are not accepted; use PNG/JPEG/WebP"
        )
    settings.images_dir.mkdir(parents=True, exist_ok=True)
    target = settings.images_dir / f"{hashlib.sha256(data).hexdigest()}.{extension}"
    if not target.exists():
        temp = settings.images_dir / f".import-{secrets.token_hex(8)}.tmp"
        temp.write_bytes(data)
        temp.replace(target)
    return str(target.relative_to(settings.data_dir)), width, height
