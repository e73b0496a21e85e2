"""The built wheel is a service that starts: `pip install` of it (not editable), run from a
folder that is not the source tree, serves its pages, static files and migrates its database.

The wheel goes into a fresh venv with no dependencies of its own; a `.pth` file lends it this
environment's site-packages for torch, FastAPI and the rest (installing torch again would take
minutes and test nothing of ours). Our own code then comes only from the wheel: the test checks
that `app` is imported from the fresh venv.
"""

from __future__ import annotations

import os
import shutil
import signal
import site
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import httpx
import pytest
from api_helpers import free_port

REPO = Path(__file__).resolve().parent.parent
# What a build reads (the sdist's contents): copied so the build never writes into the checkout.
BUILD_INPUTS = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md")
BUILD_FOLDERS = ("app", "ml", "templates", "static", "migrations")


def _build_wheel(tmp_path: Path) -> Path:
    source = tmp_path / "source"
    source.mkdir()
    for name in BUILD_INPUTS:
        shutil.copy2(REPO / name, source / name)
    for name in BUILD_FOLDERS:
        shutil.copytree(REPO / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(wheels), str(source)],
        check=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    (wheel,) = wheels.glob("aogplan-*.whl")
    return wheel


def _fresh_venv(tmp_path: Path, wheel: Path) -> Path:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    # Appended after the venv's own site-packages: the wheel's `app` and `ml` come first.
    lent = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    lent |= set(site.getsitepackages())
    (Path(purelib) / "lent-dependencies.pth").write_text("\n".join(sorted(lent)) + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q",
         str(wheel)],
        check=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    return venv


@pytest.mark.slow
def test_the_installed_wheel_serves_pages_and_migrates(tmp_path: Path) -> None:
    wheel = _build_wheel(tmp_path)
    venv = _fresh_venv(tmp_path, wheel)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {
        k: v for k, v in os.environ.items() if not k.startswith("AOGPLAN_") and k != "PYTHONPATH"
    }
    env |= {
        "AOGPLAN_DATA_DIR": str(tmp_path / "data"),
        "AOGPLAN_ENVIRONMENT": "test",
        "AOGPLAN_WORKER_IN_PROCESS": "false",
    }
    where = subprocess.run(
        [str(venv / "bin" / "python"), "-c", "import app, ml; print(app.__file__, ml.__file__)"],
        cwd=elsewhere, env=env, check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    assert str(REPO) not in where and where.count(str(venv)) == 2, where

    port = free_port()
    process = subprocess.Popen(
        [str(venv / "bin" / "aogplan"), "serve", "--port", str(port), "--log-level", "warning"],
        cwd=elsewhere,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            assert process.poll() is None, process.stdout.read()
            try:
                if httpx.get(f"{base}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "the installed service did not answer in 120 s"
            time.sleep(0.3)
        login = httpx.get(f"{base}/login", timeout=10)
        assert login.status_code == 200 and "<form" in login.text, login.text[:500]
        css = httpx.get(f"{base}/static/app.css", timeout=10)
        assert css.status_code == 200 and css.text == (REPO / "static" / "app.css").read_text()
        # Migrated on start: the database answers (503 only because no model is trained yet).
        ready = httpx.get(f"{base}/readyz", timeout=10)
        assert ready.json()["database"] is True, ready.text
    finally:
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=30)
    assert "Traceback" not in output, output
    assert (tmp_path / "data" / "aogplan.db").is_file()
    assert not any(elsewhere.iterdir()), "the service wrote into its working directory"
