"""Pieces the job kinds share: model configs from job parameters, loading a registry version."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from app.config import Settings
from app.db import Database
from app.models import ModelVersion
from app.registry import active_version, get_version, load_version_file
from app.storage.errors import NotFound
from ml.models import DEFAULT_KIND, kind_info, kinds_of


def build_config(config_class: type, overrides: dict[str, Any]) -> Any:
    """A model config from a job's `config` parameter: flat fields (`{"epochs": 5}`) or its
    two parts (`{"training": {"epochs": 5}}`); unknown or bad fields named (a ValueError)."""
    try:
        return config_class.from_dict(overrides)
    except TypeError as exc:
        raise ValueError(f"{config_class.__name__}: {exc}") from None


class TrainParams(BaseModel):
    """What every training job takes: the seed, the model kind, its config, activation."""

    model_config = ConfigDict(extra="forbid")

    seed: int = 0
    kind: str | None = Field(
        default=None, description="the model kind to train (ml.models.KINDS); default: ours"
    )
    config: dict[str, Any] = Field(
        default_factory=dict,
        description="the kind's config: flat fields, or its architecture and training parts",
    )
    activate: bool = True

    def kind_and_config(self, family: str) -> tuple[str, Any]:
        """The registry kind to train and its config (ValueError naming a bad kind or field)."""
        overrides = dict(self.config)
        kind = model_kind_of(family, self.kind, overrides)
        return kind, build_config(kind_info(kind).config_class(), overrides)


def model_kind_of(family: str, kind: str | None, overrides: dict[str, Any]) -> str:
    """The registry kind a training job builds: `kind` (one of the family's kinds), or, as
    configs said before the kinds named the architecture, `config.variant` ("paper" or
    "ours", taken out of `overrides`); the family's default otherwise. ValueError naming the
    allowed kinds."""
    allowed = kinds_of(family)
    variant = overrides.pop("variant", None)
    if kind is None and variant is not None:
        kind = family if variant == "paper" else f"{family}_{variant}"
    kind = kind or DEFAULT_KIND[family]
    if kind not in allowed:
        raise ValueError(f"unknown {family} kind {kind!r}; allowed: {', '.join(allowed)}")
    return kind


def load_model(
    database: Database, settings: Settings, domain: Any, kind: str, version: int | None
) -> tuple[ModelVersion, Any]:
    """A registry version (the active one when `version` is None) and its loaded model."""
    with database.transaction(readonly=True) as session:
        row = get_version(session, kind, version) if version else active_version(session, kind)
        if row is None:
            producing = "train_aog_lstm" if kind == "aog_lstm" else "train_action_lstm"
            raise NotFound(f"active {kind} model", f"(run the {producing!r} job first)")
    return row, load_version_file(settings, row, domain)


def model_ref(row: ModelVersion) -> dict[str, Any]:
    return {"kind": row.kind, "version": row.version, "id": row.id}
