"""What a serving process holds: the loaded active model of each kind (`ModelCache`).

A poller thread notices a newly activated version (any process may activate it), loads it off
the request path, and swaps it in; requests keep getting the old model until then.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from app.config import Settings
from app.db import Database
from app.models import MODEL_KINDS, ModelVersion
from app.registry import active_version, load_version_file

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoadedModel:
    kind: str
    version: int
    version_id: int
    checksum: str
    model: Any
    # The version's stored metrics (val accuracy picks the `auto` decoder); refreshed when
    # a job records new ones for the loaded version.
    metrics: dict = field(default_factory=dict)
    # The domain it was loaded for (trained on): the planner encodes requests with it, so a
    # domain changed since (a new task, a grown vocabulary) waits for retrained models.
    domain: Any = None


class ModelCache:
    """The active model of each kind, loaded; swapped when another version becomes active.

    `get(kind)` never touches the database or the disk: it returns what is loaded. `refresh()`
    looks for changes and loads what changed (the poller thread calls it every
    `settings.model_poll_seconds`; call it directly after activating in this process).
    """

    def __init__(
        self,
        database: Database,
        settings: Settings,
        domain: Any,
        *,
        loader: Callable[[Settings, ModelVersion, Any], Any] = load_version_file,
    ) -> None:
        self.database, self.settings, self.domain = database, settings, domain
        self.loader = loader
        self._loaded: dict[str, LoadedModel] = {}
        # kind -> (version id, why it did not load): not retried every poll
        self._failed: dict[str, tuple[int, str]] = {}
        self._refresh_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def get(self, kind: str) -> LoadedModel | None:
        return self._loaded.get(kind)

    def status(self) -> dict[str, Any]:
        """For /readyz: what is loaded, and why an active version is not."""
        return {
            kind: {
                "version": self._loaded[kind].version if kind in self._loaded else None,
                "error": self._failed[kind][1] if kind in self._failed else None,
            }
            for kind in MODEL_KINDS
        }

    def refresh(self) -> dict[str, int | None]:
        """Load the active version of every kind that changed; returns kind -> loaded version."""
        with self._refresh_lock:
            with self.database.transaction(readonly=True) as session:
                active = {kind: active_version(session, kind) for kind in MODEL_KINDS}
            for kind, row in active.items():
                loaded = self._loaded.get(kind)
                if row is None:
                    # Deactivated without a replacement: keep serving what we have; a
                    # missing model is worse for clients than a slightly older one.
                    continue
                if loaded is not None and loaded.version_id == row.id:
                    if loaded.metrics != row.metrics:
                        self._loaded[kind] = replace(loaded, metrics=dict(row.metrics))
                    continue
                if kind in self._failed and self._failed[kind][0] == row.id:
                    continue
                try:
                    model = self.loader(self.settings, row, self.domain)
                except Exception as exc:
                    reason = f"{kind} v{row.version} did not load: {exc}"
                    self._failed[kind] = (row.id, reason)
                    log.error("model cache: %s", reason)
                    continue
                # One assignment: a request sees the old model or the new one, never half.
                self._loaded[kind] = LoadedModel(
                    kind, row.version, row.id, row.checksum, model, dict(row.metrics), self.domain
                )
                self._failed.pop(kind, None)
                log.info("model cache: now serving %s v%s", kind, row.version)
            return {k: (v.version if v else None) for k, v in self._loaded.items()}

    def start(self) -> ModelCache:
        """Poll for newly activated versions in a background thread."""
        if self._thread is None and self.settings.model_poll_seconds > 0:
            self._thread = threading.Thread(target=self._poll, name="model-cache", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None

    def _poll(self) -> None:
        while not self._stop.wait(self.settings.model_poll_seconds):
            try:
                self.refresh()
            except Exception:
                log.exception("model cache: refresh failed; will retry")
