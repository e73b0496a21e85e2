"""Uploaded images, treated as hostile until proven otherwise.

- The type comes from the bytes: the file must start with the PNG, JPEG or WebP signature
  and Pillow may only parse it with that one format's decoder (never guess among all of
  Pillow's plugins); the file name and the Content-Type header are ignored.
- Size limits before any decoding: bytes (`MAX_IMAGE_BYTES`), then the pixel count and side
  length from the header (`MAX_IMAGE_PIXELS`, `MAX_SIDE`), so a 20000x20000 "decompression
  bomb" is refused without allocating its pixels. A truncated or corrupt file fails to decode.
- Re-encoded from the decoded pixels into a fresh image: EXIF (GPS positions, camera serials),
  ICC profiles, text chunks and anything appended after the image data are gone.
- Stored under the sha256 of the re-encoded bytes in the images directory: no user-chosen
  part in any path, and an identical upload is stored once.
"""

from __future__ import annotations

import hashlib
import io
import os
import secrets
import struct
import unicodedata
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, ImageOps, UnidentifiedImageError

MAX_IMAGE_BYTES = 20 * 1024 * 1024
MAX_IMAGE_PIXELS = 40_000_000
MAX_SIDE = 16_384
# format -> (file extension, Content-Type)
FORMATS = {
    "PNG": ("png", "image/png"),
    "JPEG": ("jpg", "image/jpeg"),
    "WEBP": ("webp", "image/webp"),
}
CONTENT_TYPES = {f".{ext}": content_type for ext, content_type in FORMATS.values()} | {
    ".jpeg": "image/jpeg"
}
ALLOWED = "PNG, JPEG or WebP"


class UploadRejected(ValueError):
    """An upload refused with the HTTP status to answer (413 too large, 415 wrong type, 422)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


@dataclass(frozen=True)
class CleanImage:
    data: bytes
    format: str
    width: int
    height: int

    @property
    def extension(self) -> str:
        return FORMATS[self.format][0]

    @property
    def content_type(self) -> str:
        return FORMATS[self.format][1]

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


def sniff(data: bytes) -> str | None:
    """The format named by the file's signature, or None."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "PNG"
    if data.startswith(b"\xff\xd8\xff"):
        return "JPEG"
    if len(data) >= 12 and data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "WEBP"
    return None


def _describe(data: bytes) -> str:
    head = data[:512].lstrip().lower()
    if head.startswith((b"<svg", b"<?xml")) or b"<svg" in head:
        return "an SVG/XML document"
    if head.startswith((b"<!doctype html", b"<html")) or b"<script" in head:
        return "an HTML document"
    if data.startswith(b"GIF8"):
        return "a GIF image"
    if not data:
        return "an empty file"
    return "not an image this service reads"


def _check_size(width: int, height: int) -> None:
    if width > MAX_SIDE or height > MAX_SIDE or width * height > MAX_IMAGE_PIXELS:
        raise UploadRejected(
            413,
            f"image of {width}x{height} pixels over the limits ({MAX_IMAGE_PIXELS} pixels, "
            f"{MAX_SIDE} per side); refused before decoding",
        )


def clean_image(data: bytes) -> CleanImage:
    """Check and re-encode an uploaded image; UploadRejected says what is wrong."""
    if len(data) > MAX_IMAGE_BYTES:
        raise UploadRejected(413, f"image over the limit of {MAX_IMAGE_BYTES} bytes")
    kind = sniff(data)
    if kind is None:
        raise UploadRejected(
            415, f"the file is {_describe(data)}; allowed: {ALLOWED} (judged by its content)"
        )
    if kind == "PNG" and len(data) >= 24:
        # The size is in the first chunk; checked before Pillow sees the file at all.
        _check_size(*struct.unpack(">II", data[16:24]))
    try:
        with Image.open(io.BytesIO(data), formats=[kind]) as image:
            _check_size(*image.size)
            image.load()  # a truncated or corrupt file fails here
            upright = ImageOps.exif_transpose(image)  # keep the orientation EXIF encoded
            mode = (
                "RGBA"
                if upright.mode in ("RGBA", "LA", "PA") or "transparency" in upright.info
                else "RGB"
            )
            if kind == "JPEG":
                mode = "RGB"
            pixels = upright.convert(mode)
    except UploadRejected:
        raise
    except Image.DecompressionBombError:
        raise UploadRejected(
            413, "image pixel count over the limit; refused before decoding"
        ) from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, EOFError) as exc:
        raise UploadRejected(
            415, f"the {kind} image is truncated or corrupt and cannot be decoded ({exc})"[:300]
        ) from None
    # A new image from the bare pixels: no `info` (EXIF, ICC, text chunks) can ride along.
    fresh = Image.frombytes(pixels.mode, pixels.size, pixels.tobytes())
    out = io.BytesIO()
    if kind == "JPEG":
        fresh.save(out, format="JPEG", quality=92)
    elif kind == "WEBP":
        fresh.save(out, format="WEBP", lossless=True)
    else:
        fresh.save(out, format="PNG", optimize=False)
    return CleanImage(out.getvalue(), kind, *fresh.size)


def store_image(data: bytes, images_dir: Path) -> tuple[Path, CleanImage]:
    """Clean and store an image under its content hash; returns its path and the image."""
    image = clean_image(data)
    images_dir.mkdir(parents=True, exist_ok=True)
    target = images_dir / f"{image.sha256}.{image.extension}"
    if not target.exists():
        # A unique temp name, then an atomic rename: concurrent uploads never see half a file.
        temp = images_dir / f".upload-{secrets.token_hex(8)}.tmp"
        with temp.open("wb") as handle:
            handle.write(image.data)
            handle.flush()
            os.fsync(handle.fileno())
        temp.replace(target)
    return target, image


def check_filename(filename: str | None) -> None:
    """Refuse a file name that carries a path (browsers send bare names; `../` is an attack)."""
    if not filename:
        return
    parts = filename.replace("\\", "/").split("/")
    if len(parts) > 1 or ".." in parts or any(unicodedata.category(c)[0] == "C" for c in filename):
        raise UploadRejected(
            422,
            f"file name {filename[:100]!r} must be a bare name (no path, '..' or control "
            "characters)",
        )
    if len(filename) > 255:
        raise UploadRejected(422, "file name longer than 255 characters")


def display_name(filename: str | None, limit: int = 300) -> str:
    """A file name fit to show: its last path part, no control characters, bounded length."""
    name = (filename or "").replace("\\", "/").rsplit("/", 1)[-1]
    name = "".join(c for c in name if unicodedata.category(c)[0] != "C")
    return name.strip()[:limit]


def content_type_for(path: Path) -> str:
    """The Content-Type to serve a stored image with (its names are ours: hash + extension)."""
    return CONTENT_TYPES.get(path.suffix.lower(), "application/octet-stream")
