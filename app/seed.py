"""`seed_demo(settings)`: the demo data - the household domain and the benchmark splits, with
their images - loaded into the database. What `aogplan seed-demo` and `make run` do.

The benchmark is built once (`ml.household.dataset.build_benchmark(seed=0, ...)`, into
`<data_dir>/benchmark`) if it is not there. Seeding is idempotent: a split already loaded is
skipped without reading its rows, and re-importing a split changes nothing (rows are keyed
by their benchmark id).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy import func, select

from app.config import Settings
from app.db import Database, get_database, upgrade
from app.models import Scene
from app.storage.domain import install_domain
from app.storage.transfer import ImportReport, import_jsonl_file
from ml.domain.folder import load_domain_with_sources
from ml.household import DOMAIN_DIR as HOUSEHOLD_DIR
from ml.household import dataset

SPLIT_FILES = ("train", "val", "test", "test_unseen", "pool")
BENCHMARK_SEED = 0


def _rows_in(path: Path) -> int:
    with path.open("rb") as f:
        return sum(1 for line in f if line.strip())


def _loaded(database: Database, split: str) -> int:
    with database.transaction(readonly=True) as session:
        return (
            session.scalar(
                select(func.count())
                .select_from(Scene)
                .where(
                    Scene.split == split,
                    Scene.source == "synthetic",
                    Scene.external_id.is_not(None),
                )
            )
            or 0
        )


def seed_demo(
    settings: Settings,
    *,
    benchmark_dir: Path | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Load the household domain and the benchmark; returns what each split's import did."""

    database = get_database(settings)
    upgrade(database)
    with database.transaction() as session:
        install_domain(session, *load_domain_with_sources(HOUSEHOLD_DIR))
    folder = Path(benchmark_dir) if benchmark_dir else settings.benchmark_dir
    if not (folder / "stats.json").exists():
        log(f"building the household benchmark (seed {BENCHMARK_SEED}) in {folder} ...")
        dataset.build_benchmark(BENCHMARK_SEED, folder)
    reports: dict[str, Any] = {}
    for split in SPLIT_FILES:
        path = folder / f"{split}.jsonl"
        if not path.exists():
            log(f"{split}: no {path.name} in {folder}; skipped")
            continue
        rows = _rows_in(path)
        if _loaded(database, split) >= rows:
            reports[split] = "already loaded"
            continue
        report: ImportReport = import_jsonl_file(database, settings, path, trusted_images=True)
        reports[split] = report.to_dict()
        log(f"{split}: {report.summary()}")
    return reports
