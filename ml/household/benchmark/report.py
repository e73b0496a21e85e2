"""The benchmark's report: the paper's tables with our numbers beside them, as markdown, plus
the training-curve and learning-curve figures (drawn with Pillow: no plotting dependency).

`write_report(results, out)` writes out/report.md, out/training_curves.png and
out/learning_curve.png from what ml.household.benchmark.run.Bench.run() returned.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ml.household import load_household
from ml.household.benchmark import paper_tables as paper

CONFIG_TITLES = {"paper": "paper config", "ours": "ours config"}
DECODER = {"paper": "greedy", "ours": "constrained"}
SEEN = tuple(range(1, 13))
UNSEEN = (13, 14, 15)
# The paper's method rows -> our model keys ({c} = the configuration).
METHOD_KEYS = {
    "NN": "nn",
    "MLP": "mlp",
    "RNN": "{c}/rnn",
    "Ours w/ self aug": "{c}/self_aug",
    "Ours w/o AOG": "{c}/wo_aog",
    "Ours w/ AOG": "{c}/w_aog",
}
TARGETS = {"test": 0.95, "test_unseen": 0.90, "valid": 1.0, "success": 0.95}


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def _num(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


class Report:
    def __init__(self, results: dict[str, Any]) -> None:
        self.r = results
        self.models = results["models"]
        self.tasks = {t.index: t.name for t in load_household().tasks.values()}

    def metrics(self, key: str, config: str, split: str = "test") -> dict[str, Any] | None:
        key = key.format(c=config)
        entry = self.models.get(key)
        if entry is None:
            return None
        decoder = "aog" if "aog_lstm" in key else DECODER[config]
        return entry.get(f"{split}/{decoder}")

    def value(self, key: str, config: str, field: str, split: str = "test") -> float | None:
        m = self.metrics(key, config, split)
        return None if m is None else m.get(field)

    # -- the paper's tables -------------------------------------------------------------

    def table_i(self, kind: str) -> str:
        classes = paper.ACTION_CLASSES if kind == "action" else paper.OBJECT_CLASSES
        published = paper.TABLE_I_ACTIONS if kind == "action" else paper.TABLE_I_OBJECTS
        rows = []
        for method, key in METHOD_KEYS.items():
            if method in published:
                rows.append([f"{method} (paper)", *(_num(v) for v in published[method])])
            for config in ("paper", "ours"):
                m = self.metrics(key, config)
                if m is None:
                    continue
                per = m[f"{kind}_accuracy_per_class"]
                rows.append(
                    [
                        f"{method} ({CONFIG_TITLES[config]})",
                        *(_pct(per.get(c)) for c in classes),
                        _pct(m[f"{kind}_accuracy"]),
                    ]
                )
        return _table(["method", *classes, "overall"], rows)

    def by_method(self, published: dict[str, float], field: str, split: str = "test") -> str:
        rows = []
        for method, key in METHOD_KEYS.items():
            rows.append(
                [
                    method,
                    _num(published.get(method)),
                    *(_pct(self.value(key, c, field, split)) for c in ("paper", "ours")),
                ]
            )
        return _table(["method", "paper", "paper config", "ours config"], rows)

    def per_task(
        self,
        published: dict[str, Sequence[float]],
        tasks: Sequence[int],
        split: str,
        methods: Sequence[str],
    ) -> str:
        rows = []
        for method in methods:
            key = METHOD_KEYS[method]
            if method in published:
                rows.append([f"{method} (paper)", *(_num(v) for v in published[method])])
            for config in ("paper", "ours"):
                m = self.metrics(key, config, split)
                if m is None:
                    continue
                per = m["sequence_accuracy_per_task"]
                rows.append(
                    [
                        f"{method} ({CONFIG_TITLES[config]})",
                        *(_pct(per.get(self.tasks[t])) for t in tasks),
                        _pct(m["sequence_accuracy"]),
                    ]
                )
        return _table(["method", *(f"task {t}" for t in tasks), "overall"], rows)

    def simple(self, rows_spec: Sequence[tuple[str, float | None, str, str]]) -> str:
        """rows: (label, paper value, model key, split) -> paper | paper config | ours config."""
        rows = [
            [
                label,
                _num(published),
                *(
                    # a model of one configuration only (the joint softmax) has no other column
                    _pct(self.value(key, c, "sequence_accuracy", split))
                    if "{c}" in key or key.startswith(f"{c}/") or "/" not in key
                    else "–"
                    for c in ("paper", "ours")
                ),
            ]
            for label, published, key, split in rows_spec
        ]
        return _table(["method", "paper", "paper config", "ours config"], rows)

    # -- ours ---------------------------------------------------------------------------

    def ours_summary(self) -> str:
        rows = []
        for key, label in (
            ("{c}/w_aog", "Action-LSTM w/ AOG"),
            ("{c}/no_cl", "w/o CL"),
            ("{c}/wo_aog", "w/o AOG"),
            ("{c}/self_aug", "w/ self aug"),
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
                            _pct(m["sequence_accuracy"]),
                            _pct(m["success_rate"]),
                            _pct(m["valid_parse_rate"]),
                            _pct(m["mean_atomic_accuracy"]),
                            f"{m['plans_per_second']:.0f}",
                        ]
                    )
        return _table(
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
            [name, _pct(v), f"≥ {_pct(t)}", "met" if v is not None and v >= t else "MISSED"]
            for name, v, t in checks
        ]
        return _table(["target (ours config, w/ AOG)", "ours", "target", ""], rows), missed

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
                rows.append([CONFIG_TITLES[c], claim, _pct(a), _pct(b), verdict])
        return _table(["", "the paper's claim", "left", "right", "here"], rows)

    def decisions(self, key: str, config: str, split: str, top: int = 12) -> str:
        m = self.metrics(key, config, split) or {}
        errors = m.get("decision_errors") or {}
        rows = [
            [label, str(e["reached"]), str(e["wrong"]), _pct(e["accuracy"])]
            for label, e in list(errors.items())[:top]
            if e["wrong"]
        ]
        if not rows:
            return "(no wrong decision)"
        return _table(["or-node", "reached", "wrong", "accuracy"], rows)

    def curve(self) -> str:
        curve = self.r.get("curve") or {}
        sizes = sorted({int(n) for c in curve.values() for n in c})
        rows = []
        for c in ("paper", "ours"):
            for model in ("action_lstm", "aog_lstm"):
                for split in ("test", "test_unseen"):
                    rows.append(
                        [
                            CONFIG_TITLES[c],
                            model,
                            split,
                            *(
                                _pct(curve.get(c, {}).get(str(n), {}).get(split, {}).get(model))
                                for n in sizes
                            ),
                        ]
                    )
        return _table(["config", "model", "split", *(f"n={n}" for n in sizes)], rows)

    def timings(self) -> str:
        rows = [[name, f"{seconds:.1f}"] for name, seconds in self.r["stages"].items()]
        rows.append(["total", f"{self.r['wall_seconds']:.1f}"])
        return _table(["stage", "seconds"], rows)

    def throughput(self) -> str:
        rows = []
        for key, t in self.r["training"].items():
            sps = t.get("samples_per_second")
            rows.append([f"train {key}", "—" if sps is None else f"{sps:.0f} samples/s"])
        for name, g in (self.r.get("generation") or {}).items():
            rows.append([f"generate {name}", f"{g['samples_per_second']:.0f} samples/s"])
        return _table(["what", "throughput"], rows)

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
            "## Targets",
            "",
            target_table,
            "",
            ("All targets met." if not missed else "Missed: " + "; ".join(missed) + "."),
            "",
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
                f"{name}: {g['samples']} samples, {_pct(g['label_accuracy'])}% equal to the "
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

COLORS = [
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
]


def _x(value: float, log_x: bool) -> float:

    return math.log10(value) if log_x else value


class _Mapper:
    """Data coordinates -> pixels inside one panel's box."""

    def __init__(self, log_x: bool, limits: tuple[float, ...], box: tuple[float, ...]) -> None:
        self.log_x, self.limits, self.box = log_x, limits, box

    def __call__(self, x: float, y: float) -> tuple[float, float]:
        lo_x, hi_x, lo_y, hi_y = self.limits
        x0, y0, x1, y1 = self.box
        return (
            x0 + (_x(x, self.log_x) - lo_x) / (hi_x - lo_x) * (x1 - x0),
            y1 - (y - lo_y) / (hi_y - lo_y) * (y1 - y0),
        )


def line_chart(
    path: Path,
    panels: Sequence[tuple[str, str, dict[str, list[tuple[float, float]]]]],
    *,
    log_x: bool = False,
    xlabel: str = "epoch",
) -> None:
    """Panels side by side: (title, y label, {series: [(x, y)]}); plain Pillow drawing."""
    from PIL import Image, ImageDraw, ImageFont

    width, height, pad = 520, 360, 50
    image = Image.new("RGB", (width * len(panels), height), "white")
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default()
    for p, (title, ylabel, series) in enumerate(panels):
        x0, y0 = p * width + pad + 10, 30
        x1, y1 = (p + 1) * width - 20, height - pad
        points = [pt for s in series.values() for pt in s]
        if not points:
            continue
        xs = [_x(x, log_x) for x, _ in points]
        ys = [y for _, y in points]
        lo_x, hi_x = min(xs), max(xs) if max(xs) > min(xs) else min(xs) + 1
        lo_y, hi_y = min(0.0, min(ys)), max(ys) if max(ys) > 0 else 1.0
        to_px = _Mapper(log_x, (lo_x, hi_x, lo_y, hi_y), (x0, y0, x1, y1))
        draw.rectangle([x0, y0, x1, y1], outline="black")
        draw.text((x0, 8), title, fill="black", font=font)
        draw.text((x0, y1 + 28), xlabel, fill="black", font=font)
        draw.text((p * width + 4, y0), ylabel, fill="black", font=font)
        for k in range(5):
            yv = lo_y + (hi_y - lo_y) * k / 4
            _, py = to_px(10**lo_x if log_x else lo_x, yv)
            draw.line([x0 - 4, py, x0, py], fill="black")
            draw.text((x0 - 40, py - 6), f"{yv:.2f}", fill="black", font=font)
        ticks = sorted({x for x, _ in points})
        step = max(1, len(ticks) // 8)
        for xv in ticks[::step]:
            px, _ = to_px(xv, lo_y)
            draw.line([px, y1, px, y1 + 4], fill="black")
            draw.text((px - 8, y1 + 8), f"{xv:g}", fill="black", font=font)
        for i, (name, pts) in enumerate(series.items()):
            color = COLORS[i % len(COLORS)]
            pixels = [to_px(x, y) for x, y in sorted(pts)]
            if len(pixels) > 1:
                draw.line(pixels, fill=color, width=2)
            for px, py in pixels:
                draw.ellipse([px - 2, py - 2, px + 2, py + 2], fill=color)
            draw.text((x1 - 170, y0 + 6 + 14 * i), name, fill=color, font=font)
    image.save(path)


def write_report(results: dict[str, Any], out: Path) -> None:
    report = Report(results)
    (out / "report.md").write_text(report.markdown(), encoding="utf-8")
    training = results["training"]
    loss: dict[str, list[tuple[float, float]]] = {}
    val: dict[str, list[tuple[float, float]]] = {}
    for key in ("paper/w_aog", "paper/no_cl", "ours/w_aog", "ours/no_cl"):
        history = training.get(key, {}).get("history", [])
        loss[key] = [(h["epoch"], h["loss"]) for h in history]
        val[key] = [
            (h["epoch"], h["val_sequence_accuracy"])
            for h in history
            if "val_sequence_accuracy" in h
        ]
    line_chart(
        out / "training_curves.png",
        [
            ("Action-LSTM training loss", "loss", loss),
            ("validation sequence accuracy", "accuracy", val),
        ],
    )
    curve = results.get("curve") or {}
    panels = []
    for split in ("test", "test_unseen"):
        series = {}
        for c in ("paper", "ours"):
            for model in ("action_lstm", "aog_lstm"):
                series[f"{c} {model}"] = [
                    (float(n), v[split][model]) for n, v in curve.get(c, {}).items()
                ]
        panels.append((f"sequence accuracy on {split}", "accuracy", series))
    line_chart(out / "learning_curve.png", panels, log_x=True, xlabel="annotations")
