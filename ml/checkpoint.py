"""Self-describing checkpoints: a model rebuilds from its file alone.

    sha256 = save_checkpoint("model.pt", model, domain=domain, step=epoch, metrics=metrics)
    model = load_checkpoint("model.pt", domain)   # refuses a domain whose hash differs

A file holds: format version, kind (a key of ml.models.KINDS), the config,
the model spec (tokens and feature sizes; sequence models), the vocabulary, the domain's hash
and the domain itself, the state dict, the training step and the metrics. It is a torch file
read with `weights_only=True`: plain containers and tensors, no pickled code. Writes are
atomic (a temporary name in the same folder, fsync, rename), so a reader never sees half a
file, and `save_checkpoint` returns the file's sha256.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from ml.domain.domain import Domain
from ml.encode.plans import ModelSpec
from ml.models import KINDS, build_model, kind_info, legacy_kind, model_kind

FORMAT = 1


class CheckpointError(ValueError):
    """A file that is not a checkpoint of ours, or one made for another domain."""


def _plain(value: Any) -> Any:
    """Metrics as JSON-able plain values (numpy scalars, tuples and the like flattened)."""
    return json.loads(
        json.dumps(value, default=lambda v: v.item() if hasattr(v, "item") else str(v))
    )


def save_checkpoint(
    path: str | os.PathLike, model: Any, *, domain: Any, step: int = 0, metrics: dict | None = None
) -> str:
    """Write `model` atomically to `path`; returns the file's sha256 (hex)."""
    data = checkpoint_bytes(model, domain=domain, step=step, metrics=metrics)
    return _write_atomically(Path(path), data)


def checkpoint_bytes(
    model: Any, *, domain: Any, step: int = 0, metrics: dict | None = None
) -> bytes:
    """`model` as a checkpoint file's bytes (`load_checkpoint` reads them back as they are)."""
    kind = model_kind(model)
    payload: dict[str, Any] = {
        "format": FORMAT,
        "kind": kind,
        "config": model.config.to_dict(),
        "spec": model.spec.to_dict() if kind_info(kind).family == "action_lstm" else None,
        "vocabulary": domain.vocabulary.to_dict(),
        "domain_hash": domain.hash(),
        "domain": domain.to_dict(),
        "state_dict": {
            k: v.detach().cpu() if torch.is_tensor(v) else v for k, v in model.state_dict().items()
        },
        "step": int(step),
        "metrics": _plain(metrics or {}),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return buffer.getvalue()


def _write_atomically(target: Path, data: bytes) -> str:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    # The rename itself must reach the disk for the write to survive a crash.
    with contextlib.suppress(OSError):
        dir_fd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    return hashlib.sha256(data).hexdigest()


def read_checkpoint(path: str | os.PathLike | bytes) -> dict[str, Any]:
    """The checkpoint's contents (state dict included), checked to be one of ours; `path`
    may also be a file's bytes (`checkpoint_bytes`)."""
    if isinstance(path, bytes):
        source: Any = io.BytesIO(path)
        path = Path("<checkpoint bytes>")
    else:
        path = source = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a file that is not its format
        raise CheckpointError(
            f"{path}: not a readable checkpoint ({exc.__class__.__name__})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: not an aogplan checkpoint of format {FORMAT} "
            f"(found format {payload.get('format') if isinstance(payload, dict) else None!r})"
        )
    _migrate(payload)
    if payload.get("kind") not in KINDS:
        raise CheckpointError(
            f"{path}: unknown model kind {payload.get('kind')!r}; kinds: {', '.join(KINDS)}"
        )
    return payload


# The sequence models' fields that change what a trained model computes, at the values that
# files written before the field existed were trained with.
_ACTION_LSTM_BEFORE = {"distance_scale": 1.0, "absent_distance": 0.0, "scene_boxes": True}


def _migrate(payload: dict[str, Any]) -> None:
    """Files saved before the kinds named the architecture say it in config["variant"]
    (paper or ours) beside a family-wide kind: read them as the kind it names now. A
    sequence model's file without a field of `_ACTION_LSTM_BEFORE` gets its old value."""
    config = payload.get("config")
    if isinstance(config, dict) and "variant" in config and isinstance(payload.get("kind"), str):
        variant = config.pop("variant")
        with contextlib.suppress(ValueError):  # an unknown pair is refused below by kind
            payload["kind"] = legacy_kind(payload["kind"], variant)
    kind = payload.get("kind")
    if not isinstance(config, dict) or kind not in KINDS or KINDS[kind].family != "action_lstm":
        return
    part = config.get("architecture")
    part = part if isinstance(part, dict) else config
    for name, value in _ACTION_LSTM_BEFORE.items():
        if name not in part and name not in config:
            part[name] = value


def load_checkpoint(path: str | os.PathLike | bytes, domain: Any = None) -> Any:
    """Rebuild the model in `path` (eval mode). With `domain`, refuse one whose hash differs
    from the one the model was trained for; without, use the domain stored in the file."""
    payload = read_checkpoint(path)
    name = "<checkpoint bytes>" if isinstance(path, bytes) else str(path)
    if domain is None:
        domain = Domain.from_dict(payload["domain"], file=name)
    elif domain.hash() != payload["domain_hash"]:
        raise CheckpointError(
            f"{name}: the model was trained for domain {payload['domain_hash'][:12]}, but the "
            f"domain given is {domain.hash()[:12]}: its vocabulary or AOGs differ; retrain the "
            "model for this domain"
        )
    kind = payload["kind"]
    state = payload["state_dict"]
    config = kind_info(kind).config_class().from_dict(payload["config"])
    spec = ModelSpec.from_dict(payload["spec"]) if payload["spec"] is not None else None
    model = build_model(kind, config, domain, spec=spec)
    if kind == "nn":  # its buffers are sized by its training set
        model.train_images = torch.empty_like(state["train_images"])
        model.train_tasks = torch.empty_like(state["train_tasks"])
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise CheckpointError(f"{name}: the weights do not fit the {kind} model: {exc}") from None
    model.eval()
    model.checkpoint_step = payload["step"]
    model.checkpoint_metrics = payload["metrics"]
    return model
