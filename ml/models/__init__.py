"""The registry of model kinds and decoders: the one list every other part reads.

    from ml.models import KINDS, SERVED_KINDS, DECODERS, build_model, model_kind
    model = build_model("action_lstm_ours", ActionLSTMConfig(), domain, seed=0)
    model_kind(model)  # "action_lstm_ours": what a checkpoint stores and rebuilds from

A kind is one architecture, in one file: "aog_lstm" and "action_lstm" are the paper's,
"aog_lstm_ours" and "action_lstm_ours" ours, "rnn", "mlp", "joint" and "nn" the paper's
baselines ("rnn_ours": the RNN on ours). Its family says what it predicts: "aog_lstm" (a
branch at every or-node of the task's AOG) or "action_lstm" (the plan's atomic actions, one
at a time). The service stores and serves one model per family (`SERVED_KINDS`, a model
version's kind; it trains `DEFAULT_KIND`); a decoder needs a model of one family
(`DECODERS`).

Reading the names loads no torch: the web app and the CLI validate requests and arguments
against them without importing the models; `build_model` imports the kind's module.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Kind:
    name: str
    family: str  # "aog_lstm" or "action_lstm"
    model: str  # "module:Class"
    config: str  # "module:Class" of its config dataclass
    summary: str

    def model_class(self) -> type:
        return _load(self.model)

    def config_class(self) -> type:
        return _load(self.config)


_AOG_CONFIG = "ml.models.config:AOGLSTMConfig"
_ACTION_CONFIG = "ml.models.config:ActionLSTMConfig"


def _aog(name: str, model: str, summary: str) -> Kind:
    return Kind(name, "aog_lstm", model, _AOG_CONFIG, summary)


def _action(name: str, model: str, summary: str) -> Kind:
    return Kind(name, "action_lstm", model, _ACTION_CONFIG, summary)


KINDS: dict[str, Kind] = {
    k.name: k
    for k in (
        _aog(
            "aog_lstm",
            "ml.models.aog_lstm:AOGLSTM",
            "the paper's AOG-LSTM (eq. 1): an LSTM over the pruned graph, a softmax per or-node",
        ),
        _aog(
            "aog_lstm_ours",
            "ml.models.aog_lstm_ours:AOGLSTMOurs",
            "ours: a branch scorer, no LSTM unless lstm_in_scorer: leaf feasibility, the AOG's "
            "and/or logic, distances and object states",
        ),
        _action(
            "action_lstm",
            "ml.models.action_lstm:ActionLSTM",
            "the paper's Action-LSTM (eq. 5): primitive action and object at every step",
        ),
        _action(
            "action_lstm_ours",
            "ml.models.action_lstm_ours:ActionLSTMOurs",
            "ours: the Action-LSTM with object tokens, a candidate scorer and AOG feasibility",
        ),
        _action(
            "rnn",
            "ml.models.rnn:RNNBaseline",
            "the paper's RNN baseline: its Action-LSTM with a plain tanh recurrent unit",
        ),
        _action(
            "rnn_ours", "ml.models.rnn:RNNOurs", "our Action-LSTM with a plain tanh recurrent unit"
        ),
        _action(
            "mlp",
            "ml.models.mlp:MLPBaseline",
            "the paper's MLP baseline: two FC layers over task, image and the plan so far",
        ),
        _action(
            "joint",
            "ml.models.joint:JointActionLSTM",
            "the paper's ablation: one softmax over the AOGs' atomic actions, not two heads",
        ),
        _action(
            "nn",
            "ml.models.nearest:NearestNeighbour",
            "the paper's NN baseline: the plan of the nearest training sample of the same task",
        ),
    )
}

# The families the service trains, stores and serves: a model version's kind.
SERVED_KINDS: tuple[str, ...] = ("aog_lstm", "action_lstm")
# The kind the service trains for each family.
DEFAULT_KIND: dict[str, str] = {"aog_lstm": "aog_lstm_ours", "action_lstm": "action_lstm_ours"}
# The decoders /plan offers, and the family of model each one runs.
DECODERS: dict[str, str] = {
    "constrained": "action_lstm",
    "greedy": "action_lstm",
    "aog": "aog_lstm",
}
# The decoders of a sequence model (ml.decode); "aog" is the AOG-LSTM's own parse.
SEQUENCE_DECODERS: tuple[str, ...] = tuple(d for d, f in DECODERS.items() if f == "action_lstm")


def _load(path: str) -> type:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def kind_info(kind: str) -> Kind:
    """The registry entry of `kind`; ValueError naming the known kinds otherwise."""
    try:
        return KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown model kind {kind!r}; kinds: {', '.join(KINDS)}") from None


def describe(kind: str, config: Any = None) -> str:
    """What a model of `kind` is, in a sentence, for people (the Models page, a version's
    stored config): the registry's summary, and for ours' AOG-LSTM whether its config puts
    the LSTM in at all."""
    text = kind_info(kind).summary
    if kind == "aog_lstm_ours" and config is not None:
        if config.architecture.lstm_in_scorer:
            text += " (this one: with the LSTM's h_t in the branch scores)"
        else:
            text += " (this one: no LSTM)"
    return text


def family(kind: str) -> str:
    return kind_info(kind).family


def kinds_of(family_name: str) -> tuple[str, ...]:
    """The kinds of one family, the paper's first."""
    return tuple(k for k, info in KINDS.items() if info.family == family_name)


def legacy_kind(kind: str, variant: str) -> str:
    """The kind of a model saved with a `variant` in its config (paper or ours), before the
    kinds named the architecture: ("action_lstm", "ours") -> "action_lstm_ours"."""
    name = kind if variant == "paper" else f"{kind}_{variant}"
    if name not in KINDS:
        raise ValueError(f"no model kind for kind {kind!r} with variant {variant!r}")
    return name


def check_decoder(decoder: str) -> str:
    """`decoder` itself; ValueError naming the decoders otherwise."""
    if decoder not in DECODERS:
        raise ValueError(f"unknown decoder {decoder!r}; decoders: {', '.join(DECODERS)}")
    return decoder


def model_kind(model: Any) -> str:
    """The registry kind of a built model (each model class names its own)."""
    kind = getattr(model, "kind", None)
    if kind not in KINDS:
        raise ValueError(f"cannot checkpoint a {type(model).__name__}; kinds: {', '.join(KINDS)}")
    return kind


def build_model(
    kind: str, config: Any, domain: Any, *, spec: Any = None, seed: int | None = None
) -> Any:
    """A freshly initialised model of `kind`, seeded with `seed` when given.

    The AOG-LSTM reads the domain's graphs (and builds an ensemble when its architecture has
    ensemble > 1, member k seeded seed + k); a sequence model is built for `spec`
    (`model_spec(domain)` when not given: a checkpoint passes the spec it stored).
    """
    info = kind_info(kind)
    if not isinstance(config, info.config_class()):
        raise ValueError(
            f"a {kind} model takes a {info.config_class().__name__}, got {type(config).__name__}"
        )
    if info.family == "aog_lstm":
        from ml.models.ensemble import build_aog_lstm  # with torch; see the module docstring

        return build_aog_lstm(info.model_class(), config, domain, 0 if seed is None else seed)
    # Deferred with the models (both load torch): reading the registry loads no torch.
    import torch

    from ml.encode.plans import model_spec

    if spec is None:
        spec = model_spec(domain)
    if seed is not None:
        torch.manual_seed(seed)
    return info.model_class()(config, spec, domain)
