"""Hostile uploads: every one refused with a 4xx that says why; a good image re-encoded
(metadata gone), stored under its content hash, served with its type and nosniff."""

from __future__ import annotations

import hashlib
import io
import struct
import zlib

import pytest
from api_helpers import api_client, make_settings
from PIL import Image, PngImagePlugin

from app import uploads


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("uploads"))
    with api_client(settings, raise_server_exceptions=False) as client:
        client.settings = settings
        yield client


def upload(client, name: str, content: bytes, content_type: str = "image/png"):
    return client.post("/api/scenes/upload", files={"image": (name, content, content_type)})


def png(size=(32, 24), **save) -> bytes:
    out = io.BytesIO()
    Image.new("RGB", size, (10, 120, 200)).save(out, format="PNG", **save)
    return out.getvalue()


def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bomb(side: int = 20_000) -> bytes:
    """A real decompression bomb: side x side black pixels, ~400 MB raw, ~400 kB compressed."""
    compressor = zlib.compressobj(9)
    row = b"\0" * (side + 1)  # filter byte + one byte per pixel (8-bit greyscale)
    rows_per_feed = 256
    parts = [compressor.compress(row * rows_per_feed) for _ in range(side // rows_per_feed)]
    parts.append(compressor.compress(row * (side % rows_per_feed)))
    parts.append(compressor.flush())
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", b"".join(parts))
        + chunk(b"IEND", b"")
    )


def refused(response, status: int, *words: str) -> str:
    assert response.status_code == status, response.text
    message = response.json()["error"]["message"]
    for word in words:
        assert word in message, message
    return message


def test_html_named_png_is_refused_by_its_content(client) -> None:
    html = b"<!doctype html><html><script>alert(document.cookie)</script></html>"
    refused(upload(client, "cat.png", html), 415, "HTML", "PNG, JPEG or WebP")


def test_svg_with_a_script_is_refused(client) -> None:
    svg = b'<svg xmlns="http://www.w3.org/2000/svg"><script>alert(1)</script></svg>'
    refused(upload(client, "logo.svg", svg, "image/svg+xml"), 415, "SVG")
    refused(upload(client, "logo.png", b'<?xml version="1.0"?>' + svg), 415, "SVG")


def test_a_decompression_bomb_is_refused_before_decoding(client) -> None:
    bomb = png_bomb()
    assert len(bomb) < 2_000_000  # small on the wire, 400 MB once decoded
    # The refusal names the header's size: the pixels were never decoded.
    refused(upload(client, "bomb.png", bomb), 413, "20000x20000", "before decoding")


def test_a_truncated_jpeg_is_refused(client) -> None:
    out = io.BytesIO()
    Image.new("RGB", (200, 150), (200, 30, 30)).save(out, format="JPEG")
    refused(upload(client, "cut.jpg", out.getvalue()[:300], "image/jpeg"), 415, "truncated")


@pytest.mark.parametrize(
    "name", ["../../etc/passwd.png", "..\\..\\boot.png", "a/../b.png", "/etc/passwd.png"]
)
def test_a_file_name_with_a_path_is_refused(client, name) -> None:
    refused(upload(client, name, png()), 422, "bare name")


def test_other_formats_and_oversized_files_are_refused(client) -> None:
    gif = io.BytesIO()
    Image.new("P", (4, 4)).save(gif, format="GIF")
    refused(upload(client, "anim.png", gif.getvalue()), 415, "GIF")
    refused(upload(client, "empty.png", b""), 415, "empty")
    big = b"\x89PNG\r\n\x1a\n" + b"\0" * uploads.MAX_IMAGE_BYTES
    refused(upload(client, "big.png", big), 413, str(uploads.MAX_IMAGE_BYTES))
    wide = io.BytesIO()
    Image.new("L", (uploads.MAX_SIDE + 1, 1)).save(wide, format="PNG")
    refused(upload(client, "wide.png", wide.getvalue()), 413, "per side")


def test_a_good_png_is_re_encoded_under_its_hash_and_served_with_nosniff(client) -> None:
    info = PngImagePlugin.PngInfo()
    info.add_text("Comment", "<script>alert(1)</script> secret location 52.52N 13.40E")
    original = png(pnginfo=info) + b"<html><script>alert(2)</script></html>"  # trailing polyglot
    response = upload(client, "holiday.png", original)
    assert response.status_code == 201, response.text
    scene = response.json()
    assert scene["name"] == "holiday.png" and (scene["width"], scene["height"]) == (32, 24)
    served = client.get(scene["image_url"])
    assert served.status_code == 200
    assert served.headers["content-type"] == "image/png"
    assert served.headers["x-content-type-options"] == "nosniff"
    assert b"secret location" not in served.content and b"<script" not in served.content
    assert Image.open(io.BytesIO(served.content)).getpixel((0, 0)) == (10, 120, 200)
    digest = hashlib.sha256(served.content).hexdigest()
    stored = client.settings.images_dir / f"{digest}.png"
    assert stored.read_bytes() == served.content  # the name is the content's hash
    # The same picture uploaded again (another name, other metadata) is stored once.
    assert upload(client, "again.png", png()).status_code == 201
    assert len(list(client.settings.images_dir.glob(f"{digest}.*"))) == 1


def test_exif_is_stripped_and_the_declared_type_is_ignored(client) -> None:
    exif = Image.Exif()
    exif[0x010F] = "SpyCam Inc."  # Make
    exif[0x8825] = {2: (52.0, 31.0, 0.0)}  # GPSInfo: latitude
    out = io.BytesIO()
    Image.new("RGB", (40, 30), (0, 200, 0)).save(out, format="JPEG", exif=exif)
    assert b"SpyCam" in out.getvalue()
    response = upload(client, "photo.png", out.getvalue(), "image/png")  # lies about its type
    assert response.status_code == 201, response.text
    served = client.get(response.json()["image_url"])
    assert served.headers["content-type"] == "image/jpeg"  # judged by the bytes
    assert b"SpyCam" not in served.content
    assert not Image.open(io.BytesIO(served.content)).getexif()
    assert list(client.settings.images_dir.glob("*.tmp")) == []


def test_webp_is_accepted(client) -> None:
    out = io.BytesIO()
    Image.new("RGBA", (16, 16), (1, 2, 3, 128)).save(out, format="WEBP")
    response = upload(client, "x.webp", out.getvalue(), "application/octet-stream")
    assert response.status_code == 201, response.text
    assert client.get(response.json()["image_url"]).headers["content-type"] == "image/webp"
