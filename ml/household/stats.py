"""Statistics of the benchmark splits: per task counts and infeasible share, per or-node branch
frequencies, spec §6's balance rules, and the text tables `aogplan data build` prints."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from ml.domain.domain import Domain, Task
from ml.household import load_household

MIN_BRANCH_SHARE = 0.10  # every branch in >= 10% of the samples reaching its or-node
MIN_FAIL_SHARE, MAX_FAIL_SHARE = 0.08, 0.20  # infeasible share per task


def branch_counts(task: Task, labels: Iterable[tuple[int, ...]]) -> dict[int, list[int]]:
    """Or-node index -> how often each branch was chosen, over the parses given."""
    counts: dict[int, list[int]] = {}
    for choices in labels:
        walk = task.aog.walk(choices)
        for or_node, choice in zip(walk.or_nodes, choices, strict=True):
            counts.setdefault(or_node, [0] * task.aog.n_branches(or_node))[choice] += 1
    return counts


def balance_problems(task: Task, labels: Sequence[tuple[int, ...]]) -> list[str]:
    """What of spec §6's balance rules these labels of one task break (empty: none)."""
    problems = []
    n = len(labels)
    failed = sum(1 for c in labels if c[0] == 1)
    if n and not MIN_FAIL_SHARE <= failed / n <= MAX_FAIL_SHARE:
        problems.append(f"{task.name}: infeasible in {failed}/{n} samples, outside 8-20%")
    for or_node, counts in sorted(branch_counts(task, labels).items()):
        reached = sum(counts)
        for branch, count in enumerate(counts):
            if count < MIN_BRANCH_SHARE * reached:
                problems.append(
                    f"{task.name}: or-node {task.aog.or_node_label(or_node)!r} branch {branch} "
                    f"chosen {count}/{reached} times, under 10%"
                )
    return problems


def split_stats(samples: Sequence[Any], domain: Domain | None = None) -> dict[str, Any]:
    """Per task: counts, infeasible share and (labeled splits) per or-node branch counts.
    `samples` are ml.household.dataset.Sample rows (their `task` and `choices`)."""
    domain = domain or load_household()
    by_task: dict[str, list[Any]] = {}
    for s in samples:
        by_task.setdefault(s.task, []).append(s)
    tasks: dict[str, Any] = {}
    for name, items in by_task.items():
        task = domain.task(name)
        entry: dict[str, Any] = {"index": task.index, "n": len(items)}
        labeled = [s.choices for s in items if s.choices is not None]
        if labeled:
            failed = sum(1 for c in labeled if c[0] == 1)
            entry["infeasible"] = failed
            entry["fail_rate"] = round(failed / len(labeled), 4)
            entry["or_nodes"] = {
                str(or_node): {
                    "label": task.aog.or_node_label(or_node),
                    "reached": sum(counts),
                    "branches": counts,
                }
                for or_node, counts in sorted(branch_counts(task, labeled).items())
            }
            entry["balance_problems"] = balance_problems(task, labeled)
        tasks[name] = entry
    return {"n": len(samples), "tasks": tasks}


def format_stats(stats: dict[str, Any]) -> str:
    """The statistics as text tables: counts and fail rates, then branch frequencies."""
    splits = stats["splits"]
    names = list(splits)
    tasks: dict[str, int] = {}
    for split in splits.values():
        for name, entry in split["tasks"].items():
            tasks[name] = entry["index"]
    order = sorted(tasks, key=tasks.get)  # type: ignore[arg-type]
    lines = [f"household benchmark, seed {stats['seed']}", ""]
    header = f"{'#':>2} {'task':<24}" + "".join(f"{n:>18}" for n in names)
    lines += ["samples per task (infeasible share)", header, "-" * len(header)]
    for name in order:
        cells = []
        for split in names:
            entry = splits[split]["tasks"].get(name)
            if entry is None:
                cells.append(f"{'-':>18}")
            elif "fail_rate" in entry:
                cells.append(f"{entry['n']:>8} ({entry['fail_rate']:>6.1%})")
            else:
                cells.append(f"{entry['n']:>8} {'':>8}")
        lines.append(f"{tasks[name]:>2} {name:<24}" + "".join(cells))
    total = "".join(f"{splits[s]['n']:>18}" for s in names)
    lines += ["-" * len(header), f"{'':>2} {'total':<24}" + total, ""]

    labeled = [s for s in names if any("or_nodes" in e for e in splits[s]["tasks"].values())]
    lines.append("or-node branch frequencies, % of the samples reaching the or-node (b0/b1/..)")
    header = f"{'task / or-node':<52}" + "".join(f"{s:>13}" for s in labeled)
    lines += [header, "-" * len(header)]
    for name in order:
        nodes: dict[str, str] = {}
        for split in labeled:
            for key, node in splits[split]["tasks"].get(name, {}).get("or_nodes", {}).items():
                nodes.setdefault(key, node["label"])
        for key in sorted(nodes, key=int):
            cells = []
            for split in labeled:
                node = splits[split]["tasks"].get(name, {}).get("or_nodes", {}).get(key)
                if node is None:
                    cells.append(f"{'-':>13}")
                    continue
                shares = "/".join(f"{100 * c / node['reached']:.0f}" for c in node["branches"])
                cells.append(f"{shares:>13}")
            lines.append(f"{(name + ' ' + nodes[key])[:51]:<52}" + "".join(cells))
    problems = [
        p for s in names for e in splits[s]["tasks"].values() for p in e.get("balance_problems", [])
    ]
    lines += [
        "",
        "balance rules (spec §6): " + ("all met" if not problems else "; ".join(problems)),
    ]
    return "\n".join(lines)
