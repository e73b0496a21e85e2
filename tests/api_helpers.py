"""Shared pieces of the HTTP API tests: settings on a temp SQLite file, tiny real models in the
registry, an async client that runs the app's lifespan, and a real uvicorn server.

The models are the real classes (ActionLSTM, AOG-LSTM) at a tiny size, built with a fixed
seed and registered through the registry like a training job would; they are untrained, so
tests check the contract, not plan quality. `infeasible=True` builds an Action-LSTM whose
task_fail logits dominate: it always answers "infeasible", which is what the infeasible
contract and the hot-swap tests need to tell two versions apart.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import httpx
import torch
import uvicorn
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app import registry
from app.config import Settings
from app.db import get_database
from app.main import create_app
from app.storage.domain import current_domain

CUP_AND_POT = {
    "objects": [
        {"class": "cup", "bbox": [0.10, 0.50, 0.08, 0.12], "attributes": {"content": "water"}},
        {"class": "pot", "bbox": [0.60, 0.40, 0.15, 0.20]},
    ],
    "agent": {"x": 0.5, "y": 1.0},
}
PLAN_BODY = {"task": "pour_water", "scene": CUP_AND_POT, "decoder": "constrained"}


def make_settings(data_dir: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "data_dir": data_dir,
        "environment": "test",
        "worker_in_process": False,
        "model_poll_seconds": 0.05,  # hot swaps are seen quickly in tests
        # No planner processes unless a test asks for them (tests/test_plan_workers.py):
        # a batch of 256 or more would start one, a torch import, in any test.
        "plan_workers": 0,
    }
    values.update(overrides)
    return Settings(**values)


def tiny_config(config_class: Any, **wanted: Any) -> dict[str, Any]:
    """The tiny-size fields that `config_class` has (the method's configs still evolve)."""
    known = set(config_class.field_names())
    return {k: v for k, v in wanted.items() if k in known}


def tiny_aog_config() -> dict[str, Any]:
    from ml.models.config import AOGLSTMConfig

    return tiny_config(
        AOGLSTMConfig, hidden=16, feature_hidden=16, object_hidden=8, scorer_hidden=16, epochs=2,
        val_every=1,
    )  # fmt: skip


def tiny_action_config() -> dict[str, Any]:
    from ml.models.config import ActionLSTMConfig

    # The paper's Action-LSTM: its two heads are what `infeasible=True` biases. A job reads
    # `variant` as the kind, as configs said it before the kinds named the architecture.
    config = tiny_config(ActionLSTMConfig, hidden=16, feature_hidden=16, epochs=2, eval_every=1)
    return {"variant": "paper", **config}


def tiny_action_lstm(domain: Any, *, seed: int = 0, infeasible: bool = False) -> Any:
    from ml.encode.plans import model_spec
    from ml.models.action_lstm import ActionLSTM
    from ml.models.config import ActionLSTMConfig

    torch.manual_seed(seed)
    config = {k: v for k, v in tiny_action_config().items() if k != "variant"}
    model = ActionLSTM(ActionLSTMConfig(**config), model_spec(domain))
    if infeasible:
        with torch.no_grad():
            model.action_head.bias[model.spec.action_tokens.index("task_fail")] += 50.0
            model.object_head.bias[model.spec.object_tokens.index("task_fail")] += 50.0
    return model


def tiny_aog_lstm(domain: Any, *, seed: int = 0) -> Any:
    from ml.models import build_model
    from ml.models.config import AOGLSTMConfig

    return build_model("aog_lstm_ours", AOGLSTMConfig(**tiny_aog_config()), domain, seed=seed)


def register_model(
    settings: Settings,
    kind: str,
    *,
    activate: bool = True,
    metrics: dict[str, Any] | None = None,
    **build: Any,
) -> int:
    """Build a tiny model of `kind`, save it in the registry; returns its version number."""
    database = get_database(settings)
    with database.transaction(readonly=True) as session:
        domain = current_domain(session)
    model = (
        tiny_action_lstm(domain, **build)
        if kind == "action_lstm"
        else tiny_aog_lstm(domain, **build)
    )
    version = registry.save_model(
        database,
        settings,
        kind=kind,
        model=model,
        domain=domain,
        config=model.config.to_dict(),
        data_ids={},
        metrics=metrics or {"val": {"sequence_accuracy": 0.5}, "test": {"sequence_accuracy": 0.4}},
        history=[{"epoch": 1, "loss": 1.0}],
        activate=activate,
    )
    return version.version


def wait_until(
    condition: Any, timeout: float = 10.0, interval: float = 0.02, what: str = "the condition"
) -> Any:
    """Poll `condition` until it returns something truthy (returned), or fail after `timeout`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


@contextlib.asynccontextmanager
async def serving(app: FastAPI) -> AsyncIterator[httpx.AsyncClient]:
    """An async client against `app`, with its lifespan (migrations, models, batcher) running."""
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            yield client


def run(coro: Any) -> Any:
    return asyncio.run(coro)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_serve(settings: Settings, **env: str) -> tuple[subprocess.Popen, str]:
    """An `aogplan serve` process on `settings`' data directory (no in-process worker, no
    model polling; `env`: more AOGPLAN_* variables), once its /healthz answers; and its URL."""
    port = free_port()
    environment = {
        **{k: v for k, v in os.environ.items() if not k.startswith("AOGPLAN_")},
        "AOGPLAN_DATA_DIR": str(settings.data_dir),
        "AOGPLAN_ENVIRONMENT": "test",
        "AOGPLAN_WORKER_IN_PROCESS": "false",
        "AOGPLAN_MODEL_POLL_SECONDS": "0",
        **env,
    }
    aogplan = str(Path(sys.executable).parent / "aogplan")
    server = subprocess.Popen(
        [aogplan, "serve", "--port", str(port), "--log-level", "warning"],
        env=environment,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"

    def up() -> bool:
        assert server.poll() is None, "aogplan serve exited"
        try:
            return httpx.get(f"{base}/healthz", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        wait_until(up, timeout=240, interval=0.2)  # a loaded machine starts torch slowly
    except BaseException:
        stop_serve(server)
        raise
    return server, base


def stop_serve(server: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL if it has not stopped within 30 s."""
    if server.poll() is None:
        server.terminate()
    try:
        server.wait(timeout=30)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait(timeout=30)


@contextlib.contextmanager
def uvicorn_server(settings: Settings) -> Iterator[str]:
    """The real app under a real uvicorn on 127.0.0.1 and a free port; yields its base URL."""
    port = free_port()
    config = uvicorn.Config(
        create_app(settings), host="127.0.0.1", port=port, log_level="warning", lifespan="on"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    try:
        wait_until(lambda: server.started, timeout=30)
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)


def prepare_database(settings: Settings) -> None:
    """Migrate and install the domain, as the service does on start (to register models first)."""
    app = create_app(settings)

    async def start_and_stop() -> None:
        async with app.router.lifespan_context(app):
            pass

    asyncio.run(start_and_stop())


def api_key(settings: Settings, scope: str = "api") -> dict[str, str]:
    """Headers with a fresh API key of `scope` (what a program calling the API sends)."""
    from app.security.accounts import create_api_key

    with get_database(settings).transaction() as session:
        _, raw = create_api_key(session, scope, name=f"test {scope}")
    return {"Authorization": f"Bearer {raw}"}


def api_client(settings: Settings, scope: str = "api", **kwargs: Any) -> TestClient:
    """A TestClient of the app for `settings`, carrying an API key of `scope`."""
    prepare_database(settings)
    app = create_app(settings)
    return TestClient(app, headers=api_key(settings, scope), **kwargs)
