"""`aogplan bench`: the paper's experiments on the household benchmark, paper config and ours.

    aogplan bench [--quick] [--seed S] [--out DIR] [--data DIR]

For each configuration ("paper": the paper's models, SGD schedule and greedy decoding;
"ours": our AOG-LSTM and Action-LSTM variants, Adam, constrained decoding) it trains the
AOG-LSTM on the 215 annotations, generates the pool's samples, trains the Action-LSTM with the
curriculum (w/ AOG), and the ablations: w/o AOG (annotations only), w/o CL, w/ self aug, the
AOG-LSTM with and without the augmented set, the joint softmax (paper config), and the
baselines NN, MLP, RNN (annotations only, as the paper's commented-out setup says). Then a
learning curve: the main pipeline for 50, 100, 215, 430 and 860 annotations. Model selection
is on val only; test and test_unseen are scored once, at the end.

Writes DIR/bench.json, DIR/report.md, DIR/training_curves.png, DIR/aog_training.png,
DIR/learning_curve.png and the main models' checkpoints under DIR/models/. `--quick` runs the
same code paths on a smaller schedule (a fifth of the pool, a quarter of test, a few epochs):
a couple of minutes, for a smoke test; its numbers are indicative only. `--paper-schedule`
trains the paper's configuration on the paper's epoch counts (schedule.PAPER).
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from ml.checkpoint import save_checkpoint
from ml.generate import generate_samples
from ml.household import load_household
from ml.household.benchmark.charts import INSTALL_HINT, charts_available
from ml.household.benchmark.curve import LearningCurve
from ml.household.benchmark.evidence import aog_training_record, label_accuracy, quantiles
from ml.household.benchmark.report import write_report
from ml.household.benchmark.schedule import (
    CONFIGS,
    FULL,
    PAPER,
    QUICK,
    Schedule,
    action_config,
    aog_config,
    decoder_of,
    kind_of,
    subset,
    to_annotated,
)
from ml.household.dataset import build_samples, extra_train, read_split
from ml.metrics import evaluate
from ml.models.config import ActionLSTMConfig
from ml.planner import Planner
from ml.samples import AnnotatedSample, PlanSample
from ml.train.action_lstm import train_action_lstm
from ml.train.aog_lstm import train_aog_lstm


class Bench(LearningCurve):
    def __init__(
        self,
        domain: Any,
        seed: int,
        schedule: Schedule,
        out: Path,
        log: Callable[[str], None] = print,
        configs: Sequence[str] = CONFIGS,
    ) -> None:
        self.domain, self.seed, self.schedule, self.out, self.log = (
            domain,
            seed,
            schedule,
            out,
            log,
        )
        self.configs = tuple(configs)
        self.stages: dict[str, float] = {}
        self.results: dict[str, Any] = {"models": {}, "training": {}, "curve": {}}
        self.started = time.perf_counter()
        # Other work on the machine slows every stage; the report says how busy it was.
        self.load_at_start = os.getloadavg()

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        self.log(f"[{time.perf_counter() - self.started:7.1f}s] {name} ...")
        t0 = time.perf_counter()
        yield
        self.stages[name] = time.perf_counter() - t0
        self.log(f"[{time.perf_counter() - self.started:7.1f}s] {name}: {self.stages[name]:.1f}s")

    # -- data ---------------------------------------------------------------------------

    def load_data(self, data_dir: Path | None) -> dict[str, list[Any]]:
        with self.stage("data"):
            if data_dir is not None:
                rows = {
                    name: read_split(data_dir / f"{name}.jsonl", self.domain)
                    for name in ("train", "val", "pool", "test", "test_unseen")
                }
            else:
                rows = build_samples(self.seed, domain=self.domain)
        data = {
            n: [r.plan_sample() for r in rows[n]] for n in ("train", "val", "test", "test_unseen")
        }
        pool = [r.pool_item() for r in rows["pool"]]
        if self.schedule.pool is not None:
            pool = subset(pool, self.schedule.pool)
        if self.schedule.test_limit is not None:
            data["test"] = subset(data["test"], self.schedule.test_limit)
        data["pool"] = pool
        self.results["data"] = {k: len(v) for k, v in data.items()}
        return data

    # -- scoring ------------------------------------------------------------------------

    def score(
        self, key: str, model: Any, data: dict[str, list[Any]], decoders: Sequence[str]
    ) -> None:
        """Test and test_unseen metrics of one model, per decoder."""
        entry: dict[str, Any] = {}
        for decoder in decoders:
            for split in ("test", "test_unseen"):
                t0 = time.perf_counter()
                metrics = evaluate(
                    model, self.domain, data[split], decoder=decoder, with_decisions=True
                )
                metrics["plans_per_second"] = len(data[split]) / (time.perf_counter() - t0)
                entry[f"{split}/{decoder}"] = metrics
        self.results["models"][key] = entry

    def train_seq(
        self,
        key: str,
        data: dict[str, list[Any]],
        annotated: Sequence[PlanSample],
        generated: Sequence[PlanSample],
        config: ActionLSTMConfig,
        kind: str,
    ) -> Any:
        with self.stage(f"train {key}"):
            result = train_action_lstm(
                self.domain, annotated, generated, data["val"], config, seed=self.seed, kind=kind
            )
        passes = sum(h["n_samples"] for h in result.history)
        seconds = result.metrics.get("train_seconds") or self.stages[f"train {key}"]
        self.results["training"][key] = {
            "kind": kind,
            "config": config.to_dict(),
            "selected": {k: v for k, v in result.metrics.items() if not isinstance(v, dict)},
            "history": result.history,
            "samples_per_second": passes / seconds if passes else None,
        }
        return result.model

    # -- the pipelines ------------------------------------------------------------------

    def pipeline(self, name: str, data: dict[str, list[Any]]) -> None:
        s = self.schedule
        decoders = ("greedy", "constrained")
        train, val = data["train"], data["val"]
        with self.stage(f"{name}: AOG-LSTM"):
            aog_cfg = aog_config(name, s.aog_epochs[name])
            annotated = to_annotated(self.domain, train)
            result = train_aog_lstm(
                self.domain,
                annotated,
                to_annotated(self.domain, val),
                aog_cfg,
                seed=self.seed,
                kind=kind_of(name, "aog_lstm"),
            )
            aog = result.model
        self.results["training"][f"{name}/aog_lstm"] = aog_training_record(
            result, aog_cfg, kind_of(name, "aog_lstm"), annotated
        )
        self.score(f"{name}/aog_lstm", aog, data, ("aog",))
        with self.stage(f"{name}: generation"):
            generated = generate_samples(aog, self.domain, data["pool"])
        self.results.setdefault("generation", {})[name] = {
            "samples": len(generated),
            "samples_per_second": len(generated) / self.stages[f"{name}: generation"],
            "label_accuracy": label_accuracy(self.domain, generated),
            "uncertainty_quantiles": quantiles([g.uncertainty for g in generated]),
        }
        gen_plans = [PlanSample(g.task, g.scene, g.plan, g.uncertainty) for g in generated]
        with self.stage(f"{name}: AOG-LSTM w/ aug"):
            aug = to_annotated(self.domain, train) + [
                AnnotatedSample(g.task, g.scene, g.choices) for g in generated
            ]
            aog_aug = train_aog_lstm(
                self.domain,
                aug,
                to_annotated(self.domain, val),
                aog_config(name, s.aog_aug_epochs[name]),
                seed=self.seed,
                kind=kind_of(name, "aog_lstm"),
            ).model
        self.score(f"{name}/aog_lstm_aug", aog_aug, data, ("aog",))

        config = action_config(name, s)
        kind = kind_of(name, "action_lstm")
        main = self.train_seq(f"{name}/w_aog", data, train, gen_plans, config, kind)
        self.score(f"{name}/w_aog", main, data, decoders)
        models = self.out / "models"
        save_checkpoint(
            models / f"{name}-action_lstm.pt",
            main,
            domain=self.domain,
            step=config.training.epochs,
            metrics=self.results["models"][f"{name}/w_aog"],
        )
        save_checkpoint(
            models / f"{name}-aog_lstm.pt",
            aog,
            domain=self.domain,
            step=s.aog_epochs[name],
            metrics=self.results["models"][f"{name}/aog_lstm"],
        )

        no_cl = config.replace(curriculum=False)
        self.score(
            f"{name}/no_cl",
            self.train_seq(f"{name}/no_cl", data, train, gen_plans, no_cl, kind),
            data,
            decoders,
        )
        small_epochs = s.small_epochs[name]
        small = config.replace(epochs=small_epochs, curriculum_k=max(1, small_epochs))
        wo_aog = self.train_seq(f"{name}/wo_aog", data, train, [], small, kind)
        self.score(f"{name}/wo_aog", wo_aog, data, decoders)
        with self.stage(f"{name}: self labels"):
            results = Planner(self.domain, action_model=wo_aog).plan_batch(
                [(p.task, p.scene) for p in data["pool"]], decoder=decoder_of(name)
            )
            self_labeled = [
                PlanSample(p.task, p.scene, tuple(r.plan), 0.0)
                for p, r in zip(data["pool"], results, strict=True)
            ]
        self.score(
            f"{name}/self_aug",
            self.train_seq(f"{name}/self_aug", data, train, self_labeled, config, kind),
            data,
            decoders,
        )
        self.score(
            f"{name}/rnn",
            self.train_seq(f"{name}/rnn", data, train, [], small, kind_of(name, "rnn")),
            data,
            decoders,
        )
        if name == "paper":
            self.score(
                "paper/joint",
                self.train_seq("paper/joint", data, train, gen_plans, config, "joint"),
                data,
                decoders,
            )
            # The same Action-LSTM on as many oracle-labelled samples as the pool has: what
            # the paper's features allow with a perfect teacher (the tasks 1-12 only, as
            # extra_train draws them), beside what its AOG-LSTM teaches ("w/ AOG").
            oracle = [
                PlanSample(x.task, x.scene, x.plan, 0.0)
                for x in (
                    e.plan_sample()
                    for e in extra_train(len(data["pool"]), self.seed, domain=self.domain)
                )
            ]
            self.score(
                "paper/oracle_extra",
                self.train_seq("paper/oracle_extra", data, train, oracle, config, kind),
                data,
                decoders,
            )

    def baselines(self, data: dict[str, list[Any]]) -> None:
        """NN and MLP are the paper's only: trained once, scored by both decoders."""
        decoders = ("greedy", "constrained")
        small = action_config(
            "paper",
            self.schedule,
            epochs=self.schedule.small_epochs["paper"],
            curriculum_k=max(1, self.schedule.small_epochs["paper"]),
        )
        self.score("nn", self.train_seq("nn", data, data["train"], [], small, "nn"), data, decoders)
        self.score(
            "mlp", self.train_seq("mlp", data, data["train"], [], small, "mlp"), data, decoders
        )

    def run(self, data_dir: Path | None = None) -> dict[str, Any]:
        data = self.load_data(data_dir)
        for name in self.configs:
            self.pipeline(name, data)
        self.baselines(data)
        self.learning_curve(data)
        self.results["stages"] = self.stages
        self.results["wall_seconds"] = time.perf_counter() - self.started
        self.results["meta"] = {
            "seed": self.seed,
            "configs": list(self.configs),
            "schedule": asdict(self.schedule),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
            "train_threads": 1,
            "cores": os.cpu_count(),
            "machine": platform.machine(),
            "python": platform.python_version(),
            "domain_hash": self.domain.hash(),
            "load_average_at_start": self.load_at_start,
            "load_average_at_end": os.getloadavg(),
        }
        return self.results


def run_bench(
    seed: int = 0,
    quick: bool = False,
    out: str | Path = "bench-out",
    data_dir: str | Path | None = None,
    log: Callable[[str], None] = print,
    paper_schedule: bool = False,
    only: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark and write its JSON, markdown report and figures into `out`.

    `paper_schedule` trains the paper's configuration on the paper's epoch counts (PAPER);
    `only` ("paper" or "ours") runs one configuration's pipeline and learning curve (the
    baselines NN and MLP run either way)."""
    if quick and paper_schedule:
        raise ValueError("--quick and --paper-schedule exclude each other: pick one schedule")
    if only is not None and only not in CONFIGS:
        raise ValueError(f"--only {only!r}: allowed: {', '.join(CONFIGS)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    data_path = Path(data_dir) if data_dir is not None else None
    if data_path is not None and not (data_path / "train.jsonl").is_file():
        raise ValueError(f"--data {data_path} holds no train.jsonl (aogplan data build --out ...)")
    out.mkdir(parents=True, exist_ok=True)
    if not charts_available():  # said first, not after the run: the numbers come without them
        log(f"no charts: {INSTALL_HINT}")
    schedule = QUICK if quick else PAPER if paper_schedule else FULL
    bench = Bench(load_household(), seed, schedule, out, log, (only,) if only else CONFIGS)
    results = bench.run(data_path)
    flag = " --quick" if quick else " --paper-schedule" if paper_schedule else ""
    flag += f" --only {only}" if only else ""
    results["meta"]["command"] = f"aogplan bench{flag} --seed {seed} --out {out}" + (
        f" --data {data_path}" if data_path is not None else ""
    )
    (out / "bench.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    write_report(results, out)
    return results
