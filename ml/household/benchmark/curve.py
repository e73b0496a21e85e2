"""The learning curve of `aogplan bench`: each configuration's main pipeline (AOG-LSTM,
generation, Action-LSTM w/ AOG) on 50, 100, 215, 430 and 860 annotations, the ones beyond the
215 from `extra_train` (oracle-labelled, tasks 1-12), scored on test and test_unseen.

`LearningCurve` is a part of ml.household.benchmark.run.Bench: it uses its domain, seed,
schedule, configurations, stages and results.
"""

from __future__ import annotations

from typing import Any

from ml.generate import generate_samples
from ml.household.benchmark import schedule
from ml.household.dataset import extra_train
from ml.metrics import evaluate
from ml.samples import PlanSample
from ml.train.action_lstm import train_action_lstm
from ml.train.aog_lstm import train_aog_lstm


class LearningCurve:
    domain: Any
    seed: int
    schedule: Any
    configs: tuple[str, ...]
    results: dict[str, Any]
    stage: Any

    def learning_curve(self, data: dict[str, list[Any]]) -> None:
        s = self.schedule
        if not s.curve_sizes:
            return
        most = max(s.curve_sizes)
        extra = [
            x.plan_sample()
            for x in extra_train(max(0, most - len(data["train"])), self.seed, domain=self.domain)
        ]
        for name in self.configs:
            curve = self.results["curve"].setdefault(name, {})
            for n in s.curve_sizes:
                if n <= len(data["train"]):
                    train = schedule.subset(data["train"], n)
                else:
                    train = list(data["train"]) + extra[: n - len(data["train"])]
                with self.stage(f"curve {name} n={n}"):
                    aog = train_aog_lstm(
                        self.domain,
                        schedule.to_annotated(self.domain, train),
                        schedule.to_annotated(self.domain, data["val"]),
                        # the same number of sample passes as at 215 annotations, at most
                        schedule.aog_config(
                            name, min(s.aog_epochs[name], -(-s.aog_epochs[name] * 215 // n))
                        ),
                        seed=self.seed,
                        kind=schedule.kind_of(name, "aog_lstm"),
                    ).model
                    generated = [
                        PlanSample(g.task, g.scene, g.plan, g.uncertainty)
                        for g in generate_samples(aog, self.domain, data["pool"])
                    ]
                    config = schedule.action_config(name, s, epochs=s.curve_action_epochs)
                    model = train_action_lstm(
                        self.domain,
                        train,
                        generated,
                        data["val"],
                        config,
                        seed=self.seed,
                        kind=schedule.kind_of(name, "action_lstm"),
                    ).model
                curve[str(n)] = {
                    split: {
                        "action_lstm": evaluate(
                            model, self.domain, data[split], schedule.decoder_of(name)
                        )["sequence_accuracy"],
                        "aog_lstm": evaluate(aog, self.domain, data[split], "aog")[
                            "sequence_accuracy"
                        ],
                    }
                    for split in ("test", "test_unseen")
                }
