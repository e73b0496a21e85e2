"""Soft logic over the AOG (ml/models/aog_logic.py): planning runs it as TorchScript, training
eagerly; both must give the same log-odds, to the bit."""

from __future__ import annotations

import torch

from ml.household import load_household
from ml.models import build_model
from ml.models.aog_logic import aggregate_feasibility
from ml.models.config import AOGLSTMConfig


def test_planning_and_training_compute_the_same_feasibility() -> None:
    domain = load_household()
    model = build_model("aog_lstm_ours", AOGLSTMConfig(hidden=32, feature_hidden=32), domain)
    buffers = dict(model.named_buffers())
    n_rows, n_leaves = buffers["leaf_node"].shape
    generator = torch.Generator().manual_seed(0)
    for rows in (torch.tensor([3]), torch.arange(n_rows).repeat(4)):
        logit = 4 * torch.randn(len(rows), n_leaves, generator=generator)
        trained = aggregate_feasibility(model.tables, buffers, rows, logit.requires_grad_())
        with torch.inference_mode():
            planned = aggregate_feasibility(model.tables, buffers, rows, logit.detach())
        assert trained.requires_grad and not planned.requires_grad
        assert torch.equal(trained.detach(), planned)
        # Leaves that surely hold make every subtree surely feasible; the FALSE column never.
        with torch.inference_mode():
            sure = aggregate_feasibility(model.tables, buffers, rows, torch.full_like(logit, 30))
        roots = sure[:, 0]
        assert (roots > 5).all() and (sure[:, -1] < -5).all()


def test_leaving_out_the_levels_a_task_has_no_node_in_changes_no_bit() -> None:
    # A shallow task's aggregation runs only its own levels (GraphTables.row_levels); the
    # answer must be the one over every level, every column included.
    from ml.models.aog_logic import _soft_logic

    domain = load_household()
    model = build_model("aog_lstm_ours", AOGLSTMConfig(hidden=32, feature_hidden=32), domain)
    buffers = dict(model.named_buffers())
    tables = model.tables
    n_rows, n_leaves = buffers["leaf_node"].shape
    every_level = [
        (buffers[f"level{h}_nodes"], buffers[f"level{h}_children"], buffers[f"level{h}_is_or"])
        for h in range(len(tables.levels))
    ]
    assert any(len(levels) < len(every_level) for levels in tables.row_levels)
    generator = torch.Generator().manual_seed(1)
    batches = [torch.tensor([r]) for r in range(n_rows)] + [
        torch.tensor([3, 9]),
        torch.arange(n_rows),
    ]
    for rows in batches:
        logit = 6 * torch.randn(len(rows), n_leaves, generator=generator)
        full = _soft_logic(
            rows,
            buffers["leaf_node"],
            buffers["leaf_mask"],
            every_level,
            logit,
            tables.n_nodes + 2,
            -30.0,
        )
        assert torch.equal(aggregate_feasibility(tables, buffers, rows, logit), full)
        with torch.inference_mode():
            assert torch.equal(aggregate_feasibility(tables, buffers, rows, logit), full)
            # A lone row's indices come from a per-row cache the second time: the same bits.
            assert torch.equal(aggregate_feasibility(tables, buffers, rows, logit), full)
    assert len(tables._soft_logic_index) == n_rows  # each row alone took the cached path
