"""Sample generation runs with the thread count it is given (one by default) and leaves
the process's torch setting as it found it."""

from __future__ import annotations

import pytest
import torch
from aog_helpers import household_split

from ml.generate import generate_samples
from ml.household import load_household
from ml.models import build_model
from ml.models.config import AOGLSTMConfig
from ml.samples import PoolItem


@pytest.fixture(scope="module")
def model_and_pool():
    domain = load_household()
    config = AOGLSTMConfig(hidden=16, feature_hidden=16)
    model = build_model("aog_lstm_ours", config, domain, seed=0)
    pool = [
        PoolItem(s.task, s.scene, sample_id=str(i)) for i, s in enumerate(household_split(1, 3))
    ]
    return domain, model, pool


def _threads_seen(model, run) -> list[int]:
    """torch's thread count at every step the model takes during `run()`."""
    seen: list[int] = []
    original = model.step

    def step(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return original(*args, **kwargs)

    model.step = step
    try:
        run()
    finally:
        del model.step
    return seen


@pytest.mark.parametrize("threads", [None, 2])
def test_generation_uses_its_thread_count_and_restores_the_process_setting(
    model_and_pool, threads
) -> None:
    domain, model, pool = model_and_pool
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        kwargs = {} if threads is None else {"threads": threads}
        seen = _threads_seen(model, lambda: generate_samples(model, domain, pool, **kwargs))
        assert seen and set(seen) == {threads or 1}
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)


def test_a_bad_thread_count_is_refused_by_name(model_and_pool) -> None:
    domain, model, pool = model_and_pool
    with pytest.raises(ValueError, match="threads=0"):
        generate_samples(model, domain, pool, threads=0)
