"""Build hook only (everything else is in pyproject.toml): a wheel bundles the top-level
`templates/`, `static/` and `migrations/` folders as `app/_bundled/<name>/`, where
`app/resources.py` finds them once installed outside the source tree.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

RESOURCE_FOLDERS = ("templates", "static", "migrations")


class BuildWithResources(build_py):
    def run(self) -> None:
        super().run()
        if self.editable_mode:
            # An editable install reads them from the checkout itself.
            return
        for name in RESOURCE_FOLDERS:
            target = Path(self.build_lib) / "app" / "_bundled" / name
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(
                Path(__file__).parent / name,
                target,
                ignore=shutil.ignore_patterns("__pycache__", "*.pyc"),
            )


setup(cmdclass={"build_py": BuildWithResources})
