"""`aogplan bench`: its arguments and its figures (the run itself is a benchmark, not a test)."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from app.cli import main
from ml.household.benchmark.charts import line_chart
from ml.household.benchmark.paper_tables import TABLE_I_ACTIONS, TABLE_III
from ml.household.benchmark.schedule import FULL, QUICK, subset


def test_bad_arguments_get_one_readable_line(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit):
        main(["bench", "--seed", "-3"])
    assert "the seed is an integer >= 0, got -3" in capsys.readouterr().err
    assert main(["bench", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    assert "holds no train.jsonl" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "loop", "--rankings", "random,loudest"])
    assert "each one of random, uncertainty, priority; got 'random,loudest'" in (
        capsys.readouterr().err
    )
    with pytest.raises(SystemExit):
        main(["bench", "distill", "--weights", "0,1.5"])
    assert "every weight must be in [0, 1], got '0,1.5'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "distill", "--weights", "half"])
    assert "weights: comma-separated numbers, got 'half'" in capsys.readouterr().err


def test_distill_report_shows_the_students_gap_to_its_teacher() -> None:
    from ml.household.benchmark.distill import report

    def scores(student: float) -> dict:
        out: dict = {"val": {"constrained": student, "aog": 0.99}}
        for name in ("test", "test_unseen", "shifted_seen", "shifted_unseen"):
            out[name] = {"constrained": {"accuracy": student}, "aog": {"accuracy": 0.98}}
        return out

    rounds = {"0.0": scores(0.95), "0.5": scores(0.975)}
    results = {"seeds": [0], "weights": [0.0, 0.5], "reviews": 100,
               "runs": [{"seed": 0, "before": rounds, "after": rounds}]}  # fmt: skip
    lines = report(results).splitlines()
    assert "| before | 0.0 | 95.0 / 99.0 | 95.0 / 98.0 |" in lines[4]
    assert lines[5].endswith("| -0.5 / -0.5 |") and lines[4].endswith("| -3.0 / -3.0 |")
    assert lines[7].startswith("| after 100 reviews | 0.5 |")


def test_quick_is_the_same_pipeline_on_a_smaller_schedule() -> None:
    assert QUICK.pool is not None and QUICK.pool < 2600 and FULL.pool is None
    assert set(QUICK.curve_sizes) <= set(FULL.curve_sizes)
    assert FULL.curve_sizes == (50, 100, 215, 430, 860)
    for name in ("paper", "ours"):
        assert QUICK.action_epochs[name] < FULL.action_epochs[name]


def test_subset_keeps_every_task() -> None:
    class S:
        def __init__(self, task: str) -> None:
            self.task = task

    rows = [S("a")] * 10 + [S("b")] * 10 + [S("c")] * 2
    picked = subset(rows, 7)
    assert [s.task for s in picked] == ["a", "b", "c", "a", "b", "c", "a"]


def test_paper_numbers_have_every_column() -> None:
    assert all(len(v) == 14 for v in TABLE_I_ACTIONS.values())  # 13 classes + overall
    assert all(len(v) == 13 for v in TABLE_III.values())  # 12 tasks + overall
    assert TABLE_III["Ours w/ AOG"][-1] == 93.7


def test_line_chart_draws_a_png(tmp_path: Path) -> None:
    path = tmp_path / "c.png"
    line_chart(
        path,
        [
            ("loss", "loss", {"a": [(0, 1.0), (1, 0.5)], "b": [(0, 0.8)]}),
            ("curve", "acc", {"x": [(50, 0.2), (860, 0.9)]}),
        ],
        log_x=False,
    )
    image = Image.open(path)
    assert image.size[0] > image.size[1] > 100
    assert len(image.convert("RGB").getcolors(maxcolors=10_000) or []) > 3  # not blank


def test_a_run_of_one_configuration_reports_only_its_own_targets() -> None:
    """`aogplan bench --only ours` trains no paper model: its report must not list the paper
    configuration's targets as missed with no figures (nor the reverse)."""
    import json

    from ml.household.benchmark.report import Report

    recorded = json.loads((Path(__file__).parent.parent / "docs/benchmark.json").read_text())
    for only, absent, present in (
        ("ours", "## The paper's configuration: targets", "## Targets"),
        ("paper", "## Targets\n", "## The paper's configuration: targets"),
    ):
        results = {**recorded, "meta": {**recorded["meta"], "configs": [only]}}
        text = Report(results).markdown()
        assert absent not in text and present in text
    both = Report(recorded).markdown()
    assert "## Targets\n" in both and "## The paper's configuration: targets" in both
