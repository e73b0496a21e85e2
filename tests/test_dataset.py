"""The benchmark splits (spec §6) as built at the real seed, their files, and `aogplan data`."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from PIL import Image

from app.cli import main
from ml.household import load_household
from ml.household.dataset import (
    DEFAULT_SEED,
    SPLITS,
    build_benchmark,
    extra_train,
    read_split,
)
from ml.household.simulator import execute
from ml.household.stats import format_stats

DOMAIN = load_household()
# The installed console script when there is one (what a user runs), else the same entry point.
_SCRIPT = Path(sys.executable).with_name("aogplan")
AOGPLAN = (
    [str(_SCRIPT)]
    if _SCRIPT.exists()
    else [sys.executable, "-c", "import sys; from app.cli import main; sys.exit(main())"]
)
SEEN = {t.name for t in DOMAIN.tasks.values() if t.seen}
UNSEEN = {t.name for t in DOMAIN.tasks.values() if not t.seen}


@pytest.fixture(scope="session")
def benchmark_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The benchmark at the seed the project uses, without images (those are tested apart)."""
    out = tmp_path_factory.mktemp("benchmark")
    build_benchmark(DEFAULT_SEED, out, images=False)
    return out


@pytest.fixture(scope="session")
def splits(benchmark_dir: Path) -> dict:
    return {name: read_split(benchmark_dir / f"{name}.jsonl") for name in SPLITS}


def test_split_sizes_follow_the_paper(splits: dict) -> None:
    sizes = {name: len(samples) for name, samples in splits.items()}
    assert sizes == {"train": 215, "val": 240, "pool": 2600, "test": 983, "test_unseen": 75}
    per_task = {name: Counter(s.task for s in samples) for name, samples in splits.items()}
    assert set(per_task["train"]) == set(per_task["val"]) == set(per_task["test"]) == SEEN
    assert set(per_task["test_unseen"]) == UNSEEN and set(per_task["pool"]) == SEEN | UNSEEN
    assert set(per_task["train"].values()) == {17, 18}
    assert set(per_task["test_unseen"].values()) == {25}
    assert set(per_task["pool"].values()) == {173, 174}


@pytest.mark.parametrize("split", ["train", "val", "test", "test_unseen"])
def test_balance_rules_hold(splits: dict, split: str) -> None:
    """Every or-node branch in >= 10% of the samples reaching it; infeasible 8-20% per task."""
    reached: Counter = Counter()
    chosen: Counter = Counter()
    failed: Counter = Counter()
    total: Counter = Counter()
    for s in splits[split]:
        aog = DOMAIN.task(s.task).aog
        total[s.task] += 1
        failed[s.task] += not s.feasible
        for or_node, choice in zip(aog.walk(s.choices).or_nodes, s.choices, strict=True):
            reached[s.task, or_node] += 1
            chosen[s.task, or_node, choice] += 1
    for task, n in total.items():
        assert 0.08 <= failed[task] / n <= 0.20, (task, failed[task], n)
    for (task, or_node), n in reached.items():
        for branch in range(DOMAIN.task(task).aog.n_branches(or_node)):
            share = chosen[task, or_node, branch] / n
            label = DOMAIN.task(task).aog.or_node_label(or_node)
            assert share >= 0.10, (task, label, branch, chosen[task, or_node, branch], n)
    # Every or-node of every task's graph is reached somewhere in the big splits.
    if split in ("test", "test_unseen"):
        for task in total:
            assert {o for t, o in reached if t == task} == set(
                DOMAIN.task(task).aog.or_node_indices
            )


def test_every_label_is_the_oracles_and_succeeds(splits: dict) -> None:
    for name in ("train", "val", "test", "test_unseen"):
        for s in splits[name]:
            assert s.labeled and s.feasible == (s.choices[0] == 0)
            assert execute(s.task, s.scene, s.plan).success, (s.id, s.plan)


def test_pool_rows_are_unlabeled(benchmark_dir: Path, splits: dict) -> None:
    assert all(not s.labeled and s.feasible is None for s in splits["pool"])
    row = json.loads((benchmark_dir / "pool.jsonl").read_text().splitlines()[0])
    assert row["choices"] is None and row["plan"] is None and row["feasible"] is None
    assert row["id"] == "pool-00001" and row["split"] == "pool" and row["image"] is None


def test_no_scene_is_shared_between_splits(splits: dict) -> None:
    owner: dict[str, str] = {}
    for samples in splits.values():
        for s in samples:
            key = json.dumps(s.scene.to_dict(), sort_keys=True)
            assert key not in owner, (s.id, owner.get(key))
            owner[key] = s.id


def test_stats_file_matches_the_rows(benchmark_dir: Path, splits: dict) -> None:
    stats = json.loads((benchmark_dir / "stats.json").read_text())
    assert stats["seed"] == DEFAULT_SEED
    for name, samples in splits.items():
        assert stats["splits"][name]["n"] == len(samples)
        for task, entry in stats["splits"][name]["tasks"].items():
            assert entry["n"] == sum(s.task == task for s in samples)
            assert entry.get("balance_problems", []) == []
    train = stats["splits"]["train"]["tasks"]["make_tea"]
    assert train["infeasible"] == sum(
        s.task == "make_tea" and not s.feasible for s in splits["train"]
    )
    text = format_stats(stats)
    assert "balance rules (spec §6): all met" in text
    for task in DOMAIN.task_names:
        assert task in text
    assert "make_tea AddHotWater" in text


def test_same_seed_same_bytes_other_seed_other_bytes(benchmark_dir: Path, tmp_path: Path) -> None:
    build_benchmark(DEFAULT_SEED + 1, tmp_path / "other", images=False)
    for name in SPLITS:
        other = (tmp_path / "other" / f"{name}.jsonl").read_bytes()
        assert other != (benchmark_dir / f"{name}.jsonl").read_bytes()


def test_images_are_written_deterministically(tmp_path: Path) -> None:
    one = build_benchmark(3, tmp_path / "a", splits=["train"], train_per_task=2, workers=1)
    build_benchmark(3, tmp_path / "b", splits=["train"], train_per_task=2, workers=2)
    assert one["splits"]["train"]["n"] == 24
    rows = read_split(tmp_path / "a" / "train.jsonl")
    assert [r.image for r in rows] == [f"images/train-{i:05d}.png" for i in range(1, 25)]
    for r in rows:
        a, b = (tmp_path / d / r.image for d in ("a", "b"))
        assert a.read_bytes() == b.read_bytes()
        assert Image.open(a).size == r.image_size == (640, 480)
    assert (tmp_path / "a" / "train.jsonl").read_bytes() == (
        tmp_path / "b" / "train.jsonl"
    ).read_bytes()
    assert not (tmp_path / "a" / "test.jsonl").exists()


def test_a_split_does_not_depend_on_the_others(benchmark_dir: Path, tmp_path: Path) -> None:
    build_benchmark(DEFAULT_SEED, tmp_path, images=False, splits=["test_unseen"])
    expected = (benchmark_dir / "test_unseen.jsonl").read_bytes()
    assert (tmp_path / "test_unseen.jsonl").read_bytes() == expected


def test_extra_train_is_nested_and_disjoint_from_the_splits(splits: dict) -> None:
    small, large = extra_train(50, DEFAULT_SEED), extra_train(100, DEFAULT_SEED)
    assert [s.scene for s in large[:50]] == [s.scene for s in small]
    # Round robin over tasks 1-12: 100 = 8 * 12 + 4, so tasks 1-4 get one more.
    expected = {t.name: 9 if t.index <= 4 else 8 for t in DOMAIN.tasks.values() if t.seen}
    assert Counter(s.task for s in large) == expected
    keys = {json.dumps(s.scene.to_dict(), sort_keys=True) for v in splits.values() for s in v}
    for s in large:
        assert json.dumps(s.scene.to_dict(), sort_keys=True) not in keys
        assert execute(s.task, s.scene, s.plan).success
    assert 0 < sum(not s.feasible for s in large) < 40


def test_train_per_task_builds_a_bigger_training_split(tmp_path: Path) -> None:
    stats = build_benchmark(1, tmp_path, images=False, splits=["train"], train_per_task=36)
    assert stats["splits"]["train"]["n"] == 36 * 12
    assert all(e["n"] == 36 for e in stats["splits"]["train"]["tasks"].values())


# -- reading -------------------------------------------------------------------------------


def _row(benchmark_dir: Path, **changes) -> str:
    row = json.loads((benchmark_dir / "train.jsonl").read_text().splitlines()[0])
    row.update(changes)
    return json.dumps(row)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"task": "fly"}, "line 2: unknown task 'fly'; allowed: pour_cup_into_bowl"),
        ({"choices": [7]}, "line 2: .*choice 0 at or-node 'Task' is 7; allowed: 0..1"),
        (
            {"plan": ["task_fail(task_fail)"]},
            "line 2: plan \\['task_fail\\(task_fail\\)'\\] is not",
        ),
        (
            {"scene": {"objects": [{"class": "sofa"}]}},
            "line 2: objects\\[0\\].class: unknown class",
        ),
        ({"feasible": False}, "line 2: feasible is False but the plan says True"),
    ],
)
def test_read_split_names_the_line_and_the_problem(
    benchmark_dir: Path, tmp_path: Path, changes: dict, message: str
) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_text(_row(benchmark_dir) + "\n" + _row(benchmark_dir, **changes) + "\n")
    with pytest.raises(ValueError, match=f"bad.jsonl {message}"):
        read_split(path)


def test_samples_convert_to_the_method_types(splits: dict) -> None:
    s = splits["train"][0]
    assert s.annotated().choices == s.choices and s.plan_sample().plan == s.plan
    assert splits["pool"][0].pool_item().task == splits["pool"][0].task
    with pytest.raises(ValueError, match="pool-00001 \\(pool\\) is unlabeled"):
        splits["pool"][0].plan_sample()


# -- the command ---------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_build_prints_statistics_and_writes_the_files(
    benchmark_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "cli"
    result = subprocess.run(
        [*AOGPLAN, "data", "build", "--seed", str(DEFAULT_SEED), "--out", str(out), "--no-images"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "samples per task (infeasible share)" in result.stdout
    assert "or-node branch frequencies" in result.stdout
    assert "balance rules (spec §6): all met" in result.stdout
    for name in (*SPLITS, "stats"):
        suffix = "json" if name == "stats" else "jsonl"
        built = (out / f"{name}.{suffix}").read_bytes()
        assert built == (benchmark_dir / f"{name}.{suffix}").read_bytes()  # same seed, same bytes


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seed", "-3", "--out", "x"], "argument --seed: must be an integer >= 0, got -3"),
        (["--seed", "abc", "--out", "x"], "argument --seed: must be an integer >= 0, got 'abc'"),
        (["--seed", "1"], "the following arguments are required: --out"),
        (["--seed", "1", "--out", "x", "--train-per-task", "0"], "must be an integer >= 1"),
    ],
)
def test_cli_rejects_bad_arguments(argv: list[str], message: str, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["data", "build", *argv])
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_refuses_an_output_that_is_a_file(tmp_path: Path, capsys) -> None:
    target = tmp_path / "file"
    target.write_text("not a folder")
    assert main(["data", "build", "--seed", "1", "--out", str(target)]) == 1
    assert (
        f"aogplan data: error: --out {target} exists and is not a folder" in capsys.readouterr().err
    )
