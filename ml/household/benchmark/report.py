"""The benchmark's report: the paper's tables with our numbers beside them, as markdown.

`write_report(results, out)` writes out/report.md and (ml.household.benchmark.charts)
out/training_curves.png and out/learning_curve.png from what
ml.household.benchmark.run.Bench.run() returned.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ml.household.benchmark import paper_tables as paper
from ml.household.benchmark.charts import charts_available, write_charts
from ml.household.benchmark.paper_config import PaperConfigSection
from ml.household.benchmark.tables import (
    CONFIG_TITLES,
    METHOD_KEYS,
    SEEN,
    TARGETS,
    UNSEEN,
    Tables,
    pct,
    table,
)


class Report(Tables):
    """The tables (ml.household.benchmark.tables) with the text around them."""

    # -- ours ---------------------------------------------------------------------------

    def ours_summary(self) -> str:
        rows = []
        for key, label in (
            ("{c}/w_aog", "Action-LSTM w/ AOG"),
            ("{c}/no_cl", "w/o CL"),
            ("{c}/wo_aog", "w/o AOG"),
            ("{c}/self_aug", "w/ self aug"),
            ("{c}/oracle_extra", "w/ oracle labels"),
            ("{c}/aog_lstm", "AOG-LSTM"),
            ("{c}/rnn", "RNN"),
            ("mlp", "MLP"),
            ("nn", "NN"),
        ):
            for config in ("paper", "ours"):
                entry = self.models.get(key.format(c=config))
                if entry is None or (key in ("mlp", "nn") and config == "ours"):
                    continue
                for name, m in sorted(entry.items()):
                    split, decoder = name.split("/")
                    rows.append(
                        [
                            label if "{c}" not in key else f"{label} ({config})",
                            split,
                            decoder,
                            pct(m["sequence_accuracy"]),
                            pct(m["success_rate"]),
                            pct(m["valid_parse_rate"]),
                            pct(m["mean_atomic_accuracy"]),
                            f"{m['plans_per_second']:.0f}",
                        ]
                    )
        return table(
            [
                "model",
                "split",
                "decoder",
                "sequence",
                "success",
                "valid parse",
                "mean atomic",
                "plans/s",
            ],
            rows,
        )

    def targets(self) -> tuple[str, list[str]]:
        test = self.metrics("{c}/w_aog", "ours", "test") or {}
        unseen = self.metrics("{c}/w_aog", "ours", "test_unseen") or {}
        checks = [
            ("sequence accuracy, test", test.get("sequence_accuracy"), TARGETS["test"]),
            (
                "sequence accuracy, test_unseen",
                unseen.get("sequence_accuracy"),
                TARGETS["test_unseen"],
            ),
            ("valid plans (constrained), test", test.get("valid_parse_rate"), TARGETS["valid"]),
            (
                "valid plans (constrained), test_unseen",
                unseen.get("valid_parse_rate"),
                TARGETS["valid"],
            ),
            ("success in the simulator, test", test.get("success_rate"), TARGETS["success"]),
            (
                "success in the simulator, test_unseen",
                unseen.get("success_rate"),
                TARGETS["success"],
            ),
        ]
        missed = [name for name, v, t in checks if v is None or v < t]
        rows = [
            [name, pct(v), f"≥ {pct(t)}", "met" if v is not None and v >= t else "MISSED"]
            for name, v, t in checks
        ]
        return table(["target (ours config, w/ AOG)", "ours", "target", ""], rows), missed

    def target_sections(self, target_table: str, missed: list[str]) -> list[str]:
        """Each configuration's targets, for the configurations the run trained: a run of
        one (`--only`) has no figures to hold the other's targets against."""
        configs = self.r["meta"].get("configs", ("paper", "ours"))
        parts: list[str] = []
        if "ours" in configs:
            verdict = "All targets met." if not missed else "Missed: " + "; ".join(missed) + "."
            parts += ["## Targets", "", target_table, "", verdict, ""]
        if "paper" in configs:
            parts += [
                "## The paper's configuration: targets, its AOG-LSTM's training, its teachers",
                "",
                PaperConfigSection(self.r).markdown(),
                "",
            ]
        return parts

    def claims(self) -> str:
        def seq(key: str, c: str, split: str = "test") -> float | None:
            return self.value(key, c, "sequence_accuracy", split)

        rows = []
        for c in ("paper", "ours"):
            pairs = [
                ("w/ AOG > w/o AOG (test)", seq("{c}/w_aog", c), seq("{c}/wo_aog", c)),
                (
                    "w/ AOG > w/o AOG (test_unseen)",
                    seq("{c}/w_aog", c, "test_unseen"),
                    seq("{c}/wo_aog", c, "test_unseen"),
                ),
                (
                    "w/ AOG > w/ self aug (test_unseen)",
                    seq("{c}/w_aog", c, "test_unseen"),
                    seq("{c}/self_aug", c, "test_unseen"),
                ),
                ("CL > no CL", seq("{c}/w_aog", c), seq("{c}/no_cl", c)),
                ("Action-LSTM w/ AOG > RNN", seq("{c}/w_aog", c), seq("{c}/rnn", c)),
                ("Action-LSTM w/ AOG > MLP", seq("{c}/w_aog", c), seq("mlp", c)),
                ("Action-LSTM w/ AOG > NN", seq("{c}/w_aog", c), seq("nn", c)),
                (
                    "Action-LSTM w/ aug > AOG-LSTM w/ aug",
                    seq("{c}/w_aog", c),
                    seq("{c}/aog_lstm_aug", c),
                ),
                (
                    "AOG-LSTM w/o aug > Action-LSTM w/o aug",
                    seq("{c}/aog_lstm", c),
                    seq("{c}/wo_aog", c),
                ),
            ]
            if c == "paper":
                pairs.append(
                    ("factored heads > joint softmax", seq("{c}/w_aog", c), seq("paper/joint", c))
                )
            for claim, a, b in pairs:
                verdict = "–" if a is None or b is None else ("holds" if a > b else "does not hold")
                rows.append([CONFIG_TITLES[c], claim, pct(a), pct(b), verdict])
        return table(["", "the paper's claim", "left", "right", "here"], rows)

    def markdown(self) -> str:
        meta = self.r["meta"]
        target_table, missed = self.targets()
        gen = self.r.get("generation") or {}
        parts = [
            "# Benchmark: the paper's tables on the household benchmark",
            "",
            f"Command: `{meta.get('command', 'aogplan bench')}` (seed {meta['seed']}). "
            f"Machine: {meta['cores']} cores ({meta['machine']}), torch {meta['torch']}, "
            f"training on {meta['train_threads']} thread (see ml/train/context.py for why). "
            f"Wall time {self.r['wall_seconds'] / 60:.1f} min (load average "
            f"{meta.get('load_average_at_start', ['?'])[0]:.1f} at the start, "
            f"{meta.get('load_average_at_end', ['?'])[0]:.1f} at the end: other work shared "
            "the cores). Data: " + ", ".join(f"{k} {v}" for k, v in self.r["data"].items()) + ".",
            "",
            "Two configurations side by side: **paper config** (the paper's models and SGD "
            "schedule, greedy decoding) and **ours config** (the 'ours' AOG-LSTM and "
            "Action-LSTM variants, constrained decoding). The paper's numbers are on its own "
            "data (1,284 real images); ours on the synthetic household benchmark. Model "
            "selection on val only; test and test_unseen are scored once.",
            "",
            *self.target_sections(target_table, missed),
            "## Table I: primitive-action accuracy per class",
            "",
            self.table_i("action"),
            "",
            "## Table I (cont.): object accuracy per class",
            "",
            self.table_i("object"),
            "",
            "## Table II: mean atomic-action accuracy",
            "",
            self.by_method(paper.TABLE_II, "mean_atomic_accuracy"),
            "",
            "## Table III: sequence accuracy, tasks 1-12",
            "",
            self.per_task(paper.TABLE_III, SEEN, "test", list(METHOD_KEYS)),
            "",
            "## Table IV: sequence accuracy on the unseen tasks 13-15",
            "",
            self.per_task(
                paper.TABLE_IV,
                UNSEEN,
                "test_unseen",
                ["Ours w/ self aug", "Ours w/o AOG", "Ours w/ AOG"],
            ),
            "",
            self.simple(
                [("AOG-LSTM (unseen)", paper.AOG_LSTM_UNSEEN, "{c}/aog_lstm", "test_unseen")]
            ),
            "",
            "## Table V: AOG-LSTM vs Action-LSTM, with and without the augmented set",
            "",
            self.simple(
                [
                    ("AOG-LSTM w/o aug", paper.TABLE_V["AOG-LSTM w/o aug"], "{c}/aog_lstm", "test"),
                    (
                        "AOG-LSTM w/ aug",
                        paper.TABLE_V["AOG-LSTM w/ aug"],
                        "{c}/aog_lstm_aug",
                        "test",
                    ),
                    (
                        "Action-LSTM w/o aug",
                        paper.TABLE_V["Action-LSTM w/o aug"],
                        "{c}/wo_aog",
                        "test",
                    ),
                    (
                        "Action-LSTM w/ aug",
                        paper.TABLE_V["Action-LSTM w/ aug"],
                        "{c}/w_aog",
                        "test",
                    ),
                ]
            ),
            "",
            "## Table VI: curriculum learning",
            "",
            self.simple(
                [
                    ("Ours w/o CL", paper.TABLE_VI["Ours w/o CL"], "{c}/no_cl", "test"),
                    ("Ours w/ CL", paper.TABLE_VI["Ours w/ CL"], "{c}/w_aog", "test"),
                ]
            ),
            "",
            "## Table VII: independent heads vs one joint softmax (paper config only)",
            "",
            self.simple(
                [
                    (
                        "Action-LSTM (joint)",
                        paper.TABLE_VII["Action-LSTM (joint)"],
                        "paper/joint",
                        "test",
                    ),
                    ("Action-LSTM", paper.TABLE_VII["Action-LSTM"], "{c}/w_aog", "test"),
                ]
            ),
            "",
            "## The paper's claims on this benchmark",
            "",
            self.claims(),
            "",
            "## Every model, both decoders, success and valid-parse rates",
            "",
            self.ours_summary(),
            "",
            "## Where the best configuration goes wrong (ours config, w/ AOG, constrained)",
            "",
            "Per or-node: how often a plan reached it with every earlier decision right, and "
            "how often it then took the other branch (`Task` = feasible vs task_fail).",
            "",
            "test:",
            "",
            self.decisions("{c}/w_aog", "ours", "test"),
            "",
            "test_unseen:",
            "",
            self.decisions("{c}/w_aog", "ours", "test_unseen"),
            "",
            "The AOG-LSTM (ours config) whose samples it learned from, on test:",
            "",
            self.decisions("{c}/aog_lstm", "ours", "test"),
            "",
            "Generated samples: "
            + "; ".join(
                f"{name}: {g['samples']} samples, {pct(g['label_accuracy'])}% equal to the "
                f"oracle's plan, uncertainty quantiles "
                + ", ".join(f"{k} {v:.3f}" for k, v in g["uncertainty_quantiles"].items())
                for name, g in gen.items()
            ),
            "",
            "## Learning curve: sequence accuracy by number of annotations",
            "",
            self.curve(),
            "",
            "![learning curve](learning_curve.png)",
            "",
            "## Training curves",
            "",
            "![training curves](training_curves.png)",
            "",
            "![AOG-LSTM training](aog_training.png)",
            "",
            "## Wall time per stage",
            "",
            self.timings(),
            "",
            "## Throughput",
            "",
            self.throughput(),
            "",
        ]
        return "\n".join(parts)


# -- figures ---------------------------------------------------------------------------------


def write_report(results: dict[str, Any], out: Path) -> None:
    """out/report.md, and the charts where matplotlib is installed (else a line says so)."""
    (out / "report.md").write_text(Report(results).markdown(), encoding="utf-8")
    if charts_available():
        write_charts(results, out)
