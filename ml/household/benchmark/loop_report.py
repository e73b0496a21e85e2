"""The report of `aogplan bench loop` (ml.household.benchmark.loop): markdown tables and the
reliability diagram, from the results the benchmark writes (loop.json)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

RANKINGS = ("random", "uncertainty", "priority")
SETS = ("test", "test_unseen", "shifted_seen", "shifted_unseen")


def _mean(values: Sequence[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


def report(results: dict[str, Any]) -> str:
    """Markdown tables: before, then per ranking and k (means over seeds)."""
    runs = results["runs"]

    def cells(getter: Callable[[dict], dict]) -> list[str]:
        row = []
        for name in SETS:
            acc = _mean([getter(r)[name]["auto"]["accuracy"] for r in runs])
            con = _mean([getter(r)[name]["constrained"]["accuracy"] for r in runs])
            aog = _mean([getter(r)[name]["aog"]["accuracy"] for r in runs])
            err = _mean([getter(r)[name]["auto"]["feasibility_errors"] for r in runs])
            row.append(f"{100 * acc:.1f} ({100 * con:.1f} / {100 * aog:.1f}) · {err:.0f}")
        ece = _mean([getter(r)["calibration"]["ece"] for r in runs])
        return row + [f"{ece:.3f}"]

    head = "| | k | recall of wrong labels in the first k | " + " | ".join(SETS) + " | ECE |"
    lines = [
        f"Seeds {results['seeds']}; means over seeds. Cells: `auto` sequence accuracy % "
        "(constrained / aog) · feasibility errors of `auto`.",
        "",
        head,
        "|" + "---|" * (len(SETS) + 4),
        "| before any review | 0 | | " + " | ".join(cells(lambda r: r["before"])) + " |",
    ]
    retrained = results.get("rankings", RANKINGS)
    for ranking in retrained:
        for k in results["k"]:
            recall = _mean([r["recall"][ranking].get(str(k), float("nan")) for r in runs])
            rec = f"{100 * recall:.0f}%" if recall == recall else "—"
            row = cells(lambda r, ranking=ranking, k=k: r["after"][ranking][str(k)])
            lines.append(f"| {ranking} | {k} | {rec} | " + " | ".join(row) + " |")
    if "priority" in retrained and "random" in retrained:
        lines += ["", *_versus(results)]
    lines += ["", "Recall of the pool's wrong generated labels within the first k:", ""]
    lines.append("| ranking | " + " | ".join(f"k={k}" for k in (25, 50, 100, 200)) + " |")
    lines.append("|---|---|---|---|---|")
    for ranking in RANKINGS:
        vals = [_mean([r["recall"][ranking][str(k)] for r in runs]) for k in (25, 50, 100, 200)]
        lines.append(f"| {ranking} | " + " | ".join(f"{100 * v:.0f}%" for v in vals) + " |")
    wrong = [f"{r['wrong_labels']} of {r['generated']}" for r in runs]
    lines += ["", f"Wrong generated labels per seed: {', '.join(wrong)}.", ""]
    bins = runs[0]["before"]["calibration"]["bins"]
    lines += ["Reliability of the AOG-LSTM's or-node probabilities on test (before, first "
              "seed):", "", "| confidence bin | or-nodes | mean confidence | accuracy |",
              "|---|---|---|---|"]  # fmt: skip
    for b in bins:
        lines.append(
            f"| {b['bin'][0]:.1f}–{b['bin'][1]:.1f} | {b['n']} | {b['conf']:.3f} | {b['acc']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def plot(results: dict[str, Any], out: Path) -> None:
    """The reliability diagram, where matplotlib is installed (it is optional here)."""
    try:
        # Deferred: matplotlib is an extra (the `bench` one), and only a drawing run needs it.
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # after use("Agg"): no display is needed
    except ImportError:
        return
    bins = results["runs"][0]["before"]["calibration"]["bins"]
    fig, ax = plt.subplots(figsize=(4, 4))
    ax.plot([0, 1], [0, 1], "--", color="grey")
    ax.plot([b["conf"] for b in bins], [b["acc"] for b in bins], "o-")
    ax.set_xlabel("confidence")
    ax.set_ylabel("accuracy")
    ax.set_title("AOG-LSTM or-nodes on test")
    fig.tight_layout()
    fig.savefig(out / "loop_reliability.png", dpi=100)
    plt.close(fig)


def _versus(results: dict[str, Any]) -> list[str]:
    """Per seed: the default order against random (`auto` accuracy, points) and against no
    review at all, on each set."""
    lines = [
        "The default order (priority) against random and against no review: `auto` sequence "
        "accuracy, points (priority - random | priority - before), per seed:",
        "",
        "| seed | k | " + " | ".join(SETS) + " |",
        "|" + "---|" * (len(SETS) + 2),
    ]
    for k in results["k"]:
        for r in results["runs"]:
            cells = []
            for name in SETS:
                p = r["after"]["priority"][str(k)][name]["auto"]["accuracy"]
                q = r["after"]["random"][str(k)][name]["auto"]["accuracy"]
                b = r["before"][name]["auto"]["accuracy"]
                cells.append(f"{100 * (p - q):+.1f} \\| {100 * (p - b):+.1f}")
            lines.append(f"| {r['seed']} | {k} | " + " | ".join(cells) + " |")
    return lines
