"""What the page tests share: a signed-in session cookie, and small seeded data with images.

Signing in goes through the security layer's own functions (a user row, a login session, the
HMAC-signed cookie), so the tests do not depend on the login form's markup.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from app.config import Settings
from app.db import get_database
from app.security import accounts, tokens
from app.security.enforce import SESSION_COOKIE
from app.security.secret import session_secret

PASSWORD = "a long test password 123"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def screenshot(page: Any, name: str) -> Path:
    """Save what the page shows now under test-artifacts/ (gitignored)."""
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path))
    return path


def session_cookie(settings: Settings, username: str = "ui-admin", role: str = "admin") -> dict:
    """A live session for a (new or existing) user; returns {name, value} of its cookie."""
    database = get_database(settings)
    with database.transaction() as session:
        user = accounts.get_user(session, username)
        if user is None:
            user = accounts.create_user(session, username, PASSWORD, role)
            session.flush()
        token = accounts.start_session(session, user, "127.0.0.1")
    return {"name": SESSION_COOKIE, "value": tokens.sign_session(session_secret(settings), token)}


def add_scene(
    settings: Settings,
    *,
    task: str = "pour_water",
    seed: int = 0,
    split: str = "train",
    with_objects: bool = True,
    name: str = "",
    annotate: bool = False,
) -> int:
    """A generated household scene with its rendered PNG; optionally the oracle's annotation.

    `with_objects=False` stores the image without its boxes: a fresh upload to label.
    """
    from app.storage.annotations import save_annotation
    from app.storage.domain import current_domain
    from app.storage.scenes import create_scene
    from ml.household.generator import generate
    from ml.household.render import render_png

    database = get_database(settings)
    with database.transaction() as session:
        domain = current_domain(session)
        scene_ml, label = generate(domain.task(task), np.random.default_rng(seed), feasible=True)
        png = render_png(scene_ml)
        images = settings.data_dir / "images"
        images.mkdir(parents=True, exist_ok=True)
        path = images / f"{hashlib.sha256(png).hexdigest()}.png"
        path.write_bytes(png)
        data = scene_ml.to_dict()
        scene = create_scene(
            session,
            domain,
            objects=data["objects"] if with_objects else [],
            agent=data["agent"],
            split=split,
            task=task,
            name=name,
            image=str(path.relative_to(settings.data_dir)),
            width=640,
            height=480,
        )
        if annotate:
            save_annotation(
                session, scene_id=scene.id, task=task, choices=list(label.choices), annotator="t"
            )
        return scene.id


def add_generated_samples(settings: Settings, scene_ids: list[int], task: str) -> list[int]:
    """Pending generated samples for (scene, task): the oracle's parse with made-up, seeded
    distributions that put 0.6-0.95 on the chosen branch; uncertainty = their mean entropy."""
    from app.models import GeneratedSample
    from app.storage.domain import current_domain, get_task
    from app.storage.scenes import get_scene, to_ml_scene
    from ml.household.oracle import annotate

    rng = np.random.default_rng(7)
    database = get_database(settings)
    ids = []
    with database.transaction() as session:
        domain = current_domain(session)
        task_row = get_task(session, task)
        version_id = task_row.versions[-1].id
        for scene_id in scene_ids:
            label = annotate(domain.task(task), to_ml_scene(get_scene(session, scene_id), domain))
            dists, entropy = [], []
            for choice in label.choices:
                p = float(rng.uniform(0.6, 0.95))
                d = [p, 1 - p] if choice == 0 else [1 - p, p]
                dists.append(d)
                entropy.append(-sum(x * np.log(x) for x in d))
            row = GeneratedSample(
                scene_id=scene_id,
                task_id=task_row.id,
                task_version_id=version_id,
                choices=list(label.choices),
                distributions=dists,
                plan=[str(a) for a in label.plan],
                feasible=label.feasible,
                uncertainty=float(np.mean(entropy)),
                review_state="pending",
            )
            session.add(row)
            session.flush()
            ids.append(row.id)
    return ids


def seed_small(settings: Settings, *, per_task: int = 2) -> dict[str, Any]:
    """A few annotated scenes per task of four seen tasks, plus pool scenes (seeded)."""
    from factories import make_dataset

    from app.storage.domain import current_domain

    database = get_database(settings)
    with database.transaction() as session:
        domain = current_domain(session)
        make_dataset(session, domain, per_task=per_task, val_per_task=1, pool_per_task=2)
    return {"per_task": per_task}


def oracle_label(settings: Settings, scene_id: int, task: str) -> Any:
    """The oracle's choices and plan for a stored scene, and the task's AOG (for walks)."""
    from app.storage.domain import current_domain
    from app.storage.scenes import get_scene, to_ml_scene
    from ml.household.oracle import annotate

    with get_database(settings).transaction(readonly=True) as session:
        domain = current_domain(session)
        label = annotate(domain.task(task), to_ml_scene(get_scene(session, scene_id), domain))
        return label, domain.task(task).aog
