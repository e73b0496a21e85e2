"""The speed benchmarks (benchmarks/) run end to end with tiny counts and report what
they measure. The figures themselves are not checked here: benchmarks are not tests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def _run(script: str, *args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    """The script in a process group of its own: if it outlives `timeout`, the group is
    killed, so that the servers it started do not go on holding the cores for later tests."""
    command = [sys.executable, str(ROOT / "benchmarks" / script), *args]
    with subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        start_new_session=True,
    ) as process:
        try:
            stdout, stderr = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
            raise
    return subprocess.CompletedProcess(command, process.returncode, stdout, stderr)


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    from ml.household.dataset import build_benchmark

    out = tmp_path_factory.mktemp("bench-data")
    build_benchmark(seed=0, out_dir=out, images=False)
    return out


def test_bench_serving_runs_and_reports_every_figure(data, tmp_path) -> None:
    out = tmp_path / "serving.json"
    done = _run(
        "bench_serving.py",
        *("--data", str(data), "--untrained", "--tool", "httpx"),
        *("--modes", "healthz,validate,validate_demo,plan,plan_demo"),
        *("--clients", "1,2", "--seconds", "0.5", "--repeats", "1", "--batch-items", "20"),
        *("--json", str(out)),
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads(out.read_text())
    modes = ("healthz", "validate", "validate_demo", "plan", "plan_demo")
    assert set(results["runs"]) == {f"{m}@{c}" for m in modes for c in (1, 2)}
    for run in results["runs"].values():
        assert run["requests"] > 0 and run["errors"] == 0
        assert run["rps"] > 0 and run["p99_ms"] >= run["p50_ms"] > 0
    assert results["plan_batch"]["items"] == 20 and results["plan_batch"]["plans_per_s"] > 0
    assert results["memory_end"]["production"]["rss_mib"] > 0
    assert results["memory_end"]["demo"]["rss_mib"] > 0
    assert "| POST /plan/validate, key (production) | 2 |" in done.stdout
    # The machine's speed at the start and the end, so that two runs can be compared.
    assert results["machine"]["speed_gauge_s"] > 0 and results["speed_gauge_end_s"] > 0
    assert f"speed gauge at start {results['machine']['speed_gauge_s']} s" in done.stdout
    assert "| GET /healthz | 2 |" in done.stdout
    # The targets that these client counts measure each have their row (p99 needs 8 clients).
    for target in (
        "with a key vs without",
        "vs GET /healthz",
        "one POST /plan alone",
        "batch of 20",
    ):
        assert f"{target}" in done.stdout, target


def test_bench_shared_store_runs_and_reports_every_figure(data, tmp_path) -> None:
    out = tmp_path / "shared.json"
    done = _run(
        "bench_shared_store.py",
        *("--data", str(data), "--untrained", "--clients", "2", "--seconds", "0.5"),
        *("--repeats", "1", "--bodies", "10", "--json", str(out)),
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads(out.read_text())
    assert results["same_plans"] is True  # the empty data directory plans the same plans
    assert set(results["ready_s"]) == {"first", "second"}
    for server in ("first", "second"):
        figures = results["plan"][server]
        assert figures["errors"] == 0 and figures["rps"] > 0 and figures["cpu_ms_per_request"] > 0
    assert results["second_over_first_rps"] > 0


def test_bench_serving_refuses_unbounded_runs() -> None:
    done = _run("bench_serving.py", "--clients", "1000", timeout=60)
    assert done.returncode == 2
    assert "--clients must be 1..256" in done.stderr


def test_bench_training_runs_and_reports_every_figure(data, tmp_path) -> None:
    out = tmp_path / "training.json"
    done = _run(
        "bench_training.py",
        *("--data", str(data), "--quick", "--repeats", "1", "--generation-items", "50"),
        *("--json", str(out), "--save", str(tmp_path / "models")),
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads(out.read_text())
    assert results["pipeline"]["wall_seconds"] > 0
    assert results["generation"]["samples_per_s"] > 0 and results["generation"]["items"] == 50
    assert results["action_epoch"]["seconds_per_epoch"] > 0
    assert 0 <= results["accuracy"]["test/valid_parse_rate"] <= 1
    assert (tmp_path / "models" / "action_lstm.pt").is_file()
    assert "full pipeline wall time" in done.stdout


def test_bench_decoding_compares_the_decoders_and_finds_the_same_plans(data, tmp_path) -> None:
    out = tmp_path / "decoding.json"
    done = _run(
        "bench_decoding.py",
        *("--data", str(data), "--batches", "1,4", "--plans", "8", "--repeats", "1"),
        *("--json", str(out)),
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads(out.read_text())
    assert set(results["figures"]) == {"1", "4"}
    for row in results["figures"].values():
        assert row["same_plans"] is True
        assert row["step"] > 0 and row["one_pass"] > 0 and row["aog"] > 0
    assert "| 1 |" in done.stdout and "one pass vs step" in done.stdout


def _untrained_checkpoints(folder: Path) -> Path:
    """The product's two kinds, untrained (seed 0), saved as a --checkpoints folder: what
    the plans are does not matter to these scripts, only that both sides get the same."""
    from ml.checkpoint import save_checkpoint
    from ml.household import load_household
    from ml.household.benchmark.schedule import QUICK, action_config, aog_config
    from ml.models import build_model

    domain = load_household()
    folder.mkdir()
    action = build_model("action_lstm_ours", action_config("ours", QUICK), domain)
    aog = build_model("aog_lstm_ours", aog_config("ours", 1), domain, seed=0)
    save_checkpoint(folder / "action_lstm.pt", action, domain=domain)
    save_checkpoint(folder / "aog_lstm.pt", aog, domain=domain)
    return folder


def test_bench_checkouts_compares_two_servers_on_the_same_plans(data, tmp_path) -> None:
    models = _untrained_checkpoints(tmp_path / "models")
    out = tmp_path / "checkouts.json"
    done = _run(
        "bench_checkouts.py",
        *("--baseline", str(ROOT), "--checkpoints", str(models), "--data", str(data)),
        *("--rounds", "1", "--singles", "3", "--fresh", "--json", str(out)),
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads(out.read_text())
    assert results["same_plans"] is True and results["seed"] == 0 and results["fresh"]
    (row,) = results["rounds"]
    for side in ("baseline", "this"):
        assert row[f"{side}_batch_plans_per_s"] > 0 and row[f"{side}_single_cpu_ms"] >= 0
    assert "| POST /plan/batch of 1000, plans/s |" in done.stdout
    assert f"at end {results['speed_gauge_end_s']} s" in done.stdout


def test_bench_inline_compares_the_loop_and_the_thread_on_the_same_plans(data, tmp_path) -> None:
    models = _untrained_checkpoints(tmp_path / "models")
    out = tmp_path / "inline.json"
    done = _run(
        "bench_inline.py",
        *("--checkpoints", str(models), "--data", str(data), "--rounds", "2"),
        *("--per-turn", "3", "--clients", "2", "--seconds", "0.3", "--json", str(out)),
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    results = json.loads(out.read_text())
    assert results["same_plans"] is True and results["decoder"] == "aog"
    assert set(results["one_client_cpu_ms_per_request"]) == {"thread", "inline"}
    assert [row["mode"] for row in results["crowd"]] == ["thread", "inline"] * 2
    assert all(row["requests"] > 0 for row in results["crowd"])
    assert "one client, server CPU ms per request: thread" in done.stdout
