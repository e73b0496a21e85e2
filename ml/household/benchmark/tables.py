"""The benchmark's results as markdown tables: the paper's tables with our numbers beside
them, per task, the learning curve, timings (ml.household.benchmark.report adds the text)."""

from __future__ import annotations

from collections.abc import Sequence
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


def pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def num(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


class Tables:
    """Reads one run's results (`Bench.run()`) and renders its tables."""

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
                rows.append([f"{method} (paper)", *(num(v) for v in published[method])])
            for config in ("paper", "ours"):
                m = self.metrics(key, config)
                if m is None:
                    continue
                per = m[f"{kind}_accuracy_per_class"]
                rows.append(
                    [
                        f"{method} ({CONFIG_TITLES[config]})",
                        *(pct(per.get(c)) for c in classes),
                        pct(m[f"{kind}_accuracy"]),
                    ]
                )
        return table(["method", *classes, "overall"], rows)

    def by_method(self, published: dict[str, float], field: str, split: str = "test") -> str:
        rows = []
        for method, key in METHOD_KEYS.items():
            rows.append(
                [
                    method,
                    num(published.get(method)),
                    *(pct(self.value(key, c, field, split)) for c in ("paper", "ours")),
                ]
            )
        return table(["method", "paper", "paper config", "ours config"], rows)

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
                rows.append([f"{method} (paper)", *(num(v) for v in published[method])])
            for config in ("paper", "ours"):
                m = self.metrics(key, config, split)
                if m is None:
                    continue
                per = m["sequence_accuracy_per_task"]
                rows.append(
                    [
                        f"{method} ({CONFIG_TITLES[config]})",
                        *(pct(per.get(self.tasks[t])) for t in tasks),
                        pct(m["sequence_accuracy"]),
                    ]
                )
        return table(["method", *(f"task {t}" for t in tasks), "overall"], rows)

    def simple(self, rows_spec: Sequence[tuple[str, float | None, str, str]]) -> str:
        """rows: (label, paper value, model key, split) -> paper | paper config | ours config."""
        rows = [
            [
                label,
                num(published),
                *(
                    # a model of one configuration only (the joint softmax) has no other column
                    pct(self.value(key, c, "sequence_accuracy", split))
                    if "{c}" in key or key.startswith(f"{c}/") or "/" not in key
                    else "–"
                    for c in ("paper", "ours")
                ),
            ]
            for label, published, key, split in rows_spec
        ]
        return table(["method", "paper", "paper config", "ours config"], rows)

    def decisions(self, key: str, config: str, split: str, top: int = 12) -> str:
        m = self.metrics(key, config, split) or {}
        errors = m.get("decision_errors") or {}
        rows = [
            [label.replace("|", "\\|"), str(e["reached"]), str(e["wrong"]), pct(e["accuracy"])]
            for label, e in list(errors.items())[:top]
            if e["wrong"]
        ]
        if not rows:
            return "(no wrong decision)"
        return table(["or-node", "reached", "wrong", "accuracy"], rows)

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
                                pct(curve.get(c, {}).get(str(n), {}).get(split, {}).get(model))
                                for n in sizes
                            ),
                        ]
                    )
        return table(["config", "model", "split", *(f"n={n}" for n in sizes)], rows)

    def timings(self) -> str:
        rows = [[name, f"{seconds:.1f}"] for name, seconds in self.r["stages"].items()]
        rows.append(["total", f"{self.r['wall_seconds']:.1f}"])
        return table(["stage", "seconds"], rows)

    def throughput(self) -> str:
        rows = []
        for key, t in self.r["training"].items():
            if "samples_per_second" not in t:  # an AOG-LSTM's record: its history only
                continue
            sps = t.get("samples_per_second")
            rows.append([f"train {key}", "—" if sps is None else f"{sps:.0f} samples/s"])
        for name, g in (self.r.get("generation") or {}).items():
            rows.append([f"generate {name}", f"{g['samples_per_second']:.0f} samples/s"])
        return table(["what", "throughput"], rows)
