"""Where the service finds the files that are not Python: templates, static files, migrations.

In a source checkout (and an editable install) they are the top-level `templates/`, `static/`
and `migrations/` folders. A built wheel (`pip install .`, the Docker image) carries copies of
them inside the package, under `app/_bundled/` (setup.py puts them there), because
site-packages has no top level of our own to look in.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
BUNDLED_DIR = PACKAGE_DIR / "_bundled"
SOURCE_ROOT = PACKAGE_DIR.parent
# The folders a wheel bundles (setup.py names the same ones).
RESOURCE_FOLDERS = ("templates", "static", "migrations")


def resource_dir(name: str) -> Path:
    """The folder `name` (one of RESOURCE_FOLDERS) of this installation."""
    if name not in RESOURCE_FOLDERS:
        raise ValueError(f"unknown resource folder {name!r}; allowed: {RESOURCE_FOLDERS}")
    # The bundled copy wins: an installed package must never pick up a `templates/` that
    # happens to sit beside it in site-packages.
    bundled = BUNDLED_DIR / name
    if bundled.is_dir():
        return bundled
    return SOURCE_ROOT / name


TEMPLATES_DIR = resource_dir("templates")
STATIC_DIR = resource_dir("static")
MIGRATIONS_DIR = resource_dir("migrations")
