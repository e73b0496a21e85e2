"""Checkpoints: self-describing, atomic, rebuilt from the file alone, bound to their domain."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import torch
from action_helpers import MODEL_CASES, domain, splits, tiny_config

from ml.checkpoint import (
    CheckpointError,
    checkpoint_bytes,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from ml.domain.domain import Domain
from ml.models import build_model
from ml.models.config import AOGLSTMConfig
from ml.planner import Planner
from ml.train.action_lstm import train_action_lstm
from ml.train.aog_lstm import train_aog_lstm


def _items(n: int = 12) -> list:
    return [(s.task, s.scene) for s in splits()["val"][:n]] + [
        (s.task, s.scene) for s in splits()["test_unseen"][:4]
    ]


def _trained(kind: str):  # type: ignore[no-untyped-def]
    data = splits()
    config = tiny_config(epochs=1)
    return train_action_lstm(
        domain(), data["train"][:40], [], data["val"][:8], config, seed=0, kind=kind
    ).model


def _plans(model, decoder: str) -> list:  # type: ignore[no-untyped-def]
    results = Planner.for_model(domain(), model).plan_batch(_items(), decoder=decoder)
    return [(r.feasible, [(str(a), round(p, 6)) for a, p in r.steps]) for r in results]


@pytest.mark.parametrize("kind", MODEL_CASES)
def test_save_then_load_gives_identical_outputs(kind: str, tmp_path: Path) -> None:
    model = _trained(kind)
    path = tmp_path / "model.pt"
    digest = save_checkpoint(path, model, domain=domain(), step=7, metrics={"acc": 0.5})
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    loaded = load_checkpoint(path, domain())
    assert type(loaded) is type(model)
    assert (loaded.checkpoint_step, loaded.checkpoint_metrics) == (7, {"acc": 0.5})
    for decoder in ("constrained", "greedy"):
        assert _plans(loaded, decoder) == _plans(model, decoder)


@pytest.mark.parametrize("kind", ["aog_lstm", "aog_lstm_ours"])
def test_aog_lstm_round_trip(kind: str, tmp_path: Path) -> None:
    data = splits()
    annotated = [domain().tasks[s.task].aog.choices_for_plan(s.plan) for s in data["train"][:30]]
    from ml.samples import AnnotatedSample

    samples = [
        AnnotatedSample(s.task, s.scene, tuple(c))
        for s, c in zip(data["train"][:30], annotated, strict=True)
    ]
    config = AOGLSTMConfig(epochs=1, hidden=16, feature_hidden=16)
    model = train_aog_lstm(domain(), samples, [], config, seed=0, kind=kind).model
    save_checkpoint(tmp_path / "aog.pt", model, domain=domain(), step=1, metrics={})
    loaded = load_checkpoint(tmp_path / "aog.pt", domain())
    assert _plans(loaded, "aog") == _plans(model, "aog")


def test_refuses_a_domain_with_another_hash(tmp_path: Path) -> None:
    model = _trained("action_lstm")
    save_checkpoint(tmp_path / "m.pt", model, domain=domain(), step=0, metrics={})
    data = domain().to_dict()
    data["tasks"][0]["title"] = "a different first task"
    other = Domain.from_dict(data)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(tmp_path / "m.pt", other)
    message = str(err.value)
    assert domain().hash()[:12] in message and other.hash()[:12] in message


def test_rebuilds_from_the_file_alone(tmp_path: Path) -> None:
    model = _trained("action_lstm_ours")
    save_checkpoint(tmp_path / "m.pt", model, domain=domain(), step=3, metrics={})
    payload = read_checkpoint(tmp_path / "m.pt")
    assert {"kind", "config", "spec", "vocabulary", "domain_hash", "state_dict", "step"} <= set(
        payload
    )
    assert payload["kind"] == "action_lstm_ours" and "variant" not in payload["config"]
    loaded = load_checkpoint(tmp_path / "m.pt")  # no domain given: the stored one
    assert _plans(loaded, "constrained") == _plans(model, "constrained")


def test_a_checkpoint_as_bytes_is_the_file_and_loads_alike(tmp_path: Path) -> None:
    model = _trained("action_lstm_ours")
    data = checkpoint_bytes(model, domain=domain(), step=2, metrics={"acc": 0.25})
    digest = save_checkpoint(
        tmp_path / "m.pt", model, domain=domain(), step=2, metrics={"acc": 0.25}
    )
    assert hashlib.sha256(data).hexdigest() == digest  # the same bytes as the file
    loaded = load_checkpoint(data, domain())
    assert loaded.checkpoint_step == 2
    assert _plans(loaded, "constrained") == _plans(model, "constrained")
    with pytest.raises(CheckpointError, match="<checkpoint bytes>: not a readable checkpoint"):
        load_checkpoint(b"not a checkpoint", domain())


def test_write_is_atomic_and_leaves_no_temporary_files(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    model = _trained("mlp")
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, domain=domain(), step=0, metrics={})
    before = path.read_bytes()

    def broken_save(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, model, domain=domain(), step=1, metrics={})
    assert path.read_bytes() == before  # the old checkpoint is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]


def test_bad_files_get_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt", domain())
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(junk, domain())
    torch.save({"format": 99}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="format 1"):
        load_checkpoint(tmp_path / "future.pt", domain())


def test_a_file_written_before_the_geometry_fields_plans_as_it_was_trained(
    tmp_path: Path,
) -> None:
    # A model trained with the old reading (raw distances, absent objects at 0, boxes in the
    # rows), saved, then stripped of the fields as older files are: it must load with that
    # reading, not today's defaults, and plan exactly as before.
    data = splits()
    old = dict(distance_scale=1.0, absent_distance=0.0, scene_boxes=True)
    config = tiny_config(epochs=1, **old)
    model = train_action_lstm(
        domain(), data["train"][:40], [], data["val"][:8], config, seed=0, kind="action_lstm_ours"
    ).model
    path = tmp_path / "old.pt"
    save_checkpoint(path, model, domain=domain())
    payload = torch.load(path, weights_only=True)
    for name in old:
        del payload["config"]["architecture"][name]
    torch.save(payload, path)
    loaded = load_checkpoint(path, domain())
    assert {name: getattr(loaded.config.architecture, name) for name in old} == old
    assert _plans(loaded, "constrained") == _plans(model, "constrained")
    # The same weights read with today's defaults plan otherwise: the fields matter.
    today = build_model("action_lstm_ours", tiny_config(epochs=1), domain(), spec=model.spec)
    today.load_state_dict(model.state_dict())
    today.eval()
    assert _plans(today, "constrained") != _plans(model, "constrained")
