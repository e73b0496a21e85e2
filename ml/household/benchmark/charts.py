"""The benchmark's figures, drawn with matplotlib (the `bench` extra: pip install 'aogplan[bench]').

    write_charts(results, out)   # out/training_curves.png, aog_training.png, learning_curve.png

`line_chart` draws panels side by side, one line per series; the figures are files only
(the non-interactive Agg backend), so the benchmark runs on a machine with no display.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

Series = dict[str, list[tuple[float, float]]]
INSTALL_HINT = "the benchmark's charts need matplotlib: pip install 'aogplan[bench]'"


def charts_available() -> bool:
    """Whether matplotlib is installed (the benchmark writes its numbers without it)."""
    try:
        import matplotlib  # noqa: F401 - only asked whether it imports
    except ImportError:
        return False
    return True


def line_chart(
    path: Path,
    panels: Sequence[tuple[str, str, Series]],
    *,
    log_x: bool = False,
    xlabel: str = "epoch",
) -> None:
    """Panels side by side: (title, y label, {series: [(x, y)]}), written to `path` (PNG)."""
    # Deferred: matplotlib is an extra, and importing it costs a second that only a run
    # that draws should pay.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after use("Agg"): no display is needed

    figure, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.6), squeeze=False)
    for ax, (title, ylabel, series) in zip(axes[0], panels, strict=True):
        for name, points in series.items():
            if points:
                xs, ys = zip(*sorted(points), strict=True)
                ax.plot(xs, ys, marker="o", markersize=3, linewidth=1.5, label=name)
        if log_x:
            ax.set_xscale("log")
            ticks = sorted({x for points in series.values() for x, _ in points})
            ax.set_xticks(ticks, [f"{x:g}" for x in ticks])  # the sizes run, not powers of 10
            ax.minorticks_off()
        ax.set_title(title)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if any(series.values()):
            ax.legend(fontsize="small")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def write_charts(results: dict[str, Any], out: Path) -> None:
    """The training curves of the main Action-LSTMs and AOG-LSTMs, and the learning curve."""
    training = results["training"]
    loss: Series = {}
    val: Series = {}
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
    # The AOG-LSTMs' teacher-forced or-node accuracy per epoch: fitting vs generalising.
    or_node: Series = {}
    empty_cup: Series = {}
    for key in ("paper/aog_lstm", "ours/aog_lstm"):
        history = [h for h in training.get(key, {}).get("history", []) if h.get("member", 0) == 0]
        for split in ("train", "val"):
            or_node[f"{key} {split}"] = [
                (h["epoch"], h[f"{split}_or_node_accuracy"])
                for h in history
                if f"{split}_or_node_accuracy" in h
            ]
            empty_cup[f"{key} {split}"] = [
                (h["epoch"], h[f"{split}_per_or_node"]["EmptyCup"])
                for h in history
                if "EmptyCup" in h.get(f"{split}_per_or_node", {})
            ]
    line_chart(
        out / "aog_training.png",
        [
            ("AOG-LSTM or-node accuracy (teacher forced)", "accuracy", or_node),
            ("EmptyCup (answer: one bit of f^I)", "accuracy", empty_cup),
        ],
    )
    curve = results.get("curve") or {}
    panels = []
    for split in ("test", "test_unseen"):
        series: Series = {}
        for c in ("paper", "ours"):
            for model in ("action_lstm", "aog_lstm"):
                series[f"{c} {model}"] = [
                    (float(n), v[split][model]) for n, v in curve.get(c, {}).items()
                ]
        panels.append((f"sequence accuracy on {split}", "accuracy", series))
    line_chart(out / "learning_curve.png", panels, log_x=True, xlabel="annotations")
