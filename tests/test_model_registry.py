"""The registry of model kinds and decoders (ml.models) is the one list the API, the CLI and
the checkpoints read."""

from __future__ import annotations

import subprocess
import sys
from typing import get_args

import pytest

from app.schemas import Decoder, ModelKind
from ml.models import DECODERS, KINDS, SERVED_KINDS, build_model, kind_info, model_kind


def test_the_api_literals_are_the_registry() -> None:
    assert get_args(Decoder) == tuple(DECODERS)
    assert set(get_args(ModelKind)) == set(SERVED_KINDS)


def test_every_decoder_runs_a_served_family() -> None:
    assert set(DECODERS.values()) <= set(SERVED_KINDS)
    for kind in SERVED_KINDS:
        assert kind_info(kind).family == kind


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_kind_builds_with_its_default_config_and_names_itself(kind: str) -> None:
    from ml.household import load_household

    model = build_model(kind, kind_info(kind).config_class()(), load_household(), seed=0)
    assert model_kind(model) == kind


def test_an_unknown_kind_is_named_with_the_known_ones() -> None:
    known = r"kinds: aog_lstm, aog_lstm_ours, action_lstm, action_lstm_ours, rnn, "
    with pytest.raises(ValueError, match=rf"unknown model kind 'gpt'; {known}"):
        kind_info("gpt")


def test_a_config_of_another_model_is_refused() -> None:
    from ml.household import load_household
    from ml.models.config import AOGLSTMConfig

    with pytest.raises(ValueError, match="action_lstm model takes a ActionLSTMConfig"):
        build_model("action_lstm", AOGLSTMConfig(), load_household())


def test_reading_the_registry_loads_no_torch() -> None:
    code = "import sys, ml.models; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_training_job_takes_a_kind_or_the_variant_older_clients_send() -> None:
    from app.jobs.common import model_kind_of

    assert model_kind_of("aog_lstm", None, {}) == "aog_lstm_ours"
    overrides = {"variant": "paper", "epochs": 3}
    assert model_kind_of("action_lstm", None, overrides) == "action_lstm"
    assert overrides == {"epochs": 3}  # what is left is the config's
    assert model_kind_of("action_lstm", "rnn", {}) == "rnn"
    with pytest.raises(ValueError, match="unknown aog_lstm kind 'rnn'; allowed: aog_lstm, "):
        model_kind_of("aog_lstm", "rnn", {})
