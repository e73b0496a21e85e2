"""What bench_serving.py reports: per-figure medians over the repeats, the targets' ratios
(each taken per repeat between modes that ran back to back) and the markdown table of
docs/benchmarks.md."""

from __future__ import annotations

from typing import Any

from common import conditions, median

# The targets, all on the production path (a key on every request).
TARGETS = {
    "validate_key_vs_demo": 0.9,  # POST /plan/validate at the most clients, key vs none
    "validate_vs_healthz": 0.4,  # the same with a key vs GET /healthz
    "plan_vs_validate": 0.6,  # POST /plan vs POST /plan/validate, both with a key
    "p99_ms_8": 15.0,  # POST /plan at 8 clients
    "cpu_ms_alone": 2.5,  # server CPU of one POST /plan at a time (1 client)
    "batch_plans_per_s": 10000.0,  # POST /plan/batch with 1,000 scenes
    "batched_vs_naive": 5.0,  # micro-batching vs one forward per request (naive mode)
}


def summarize(runs: list[dict]) -> dict:
    """One figure's medians over its repeats (and every run, for the JSON)."""
    return {
        "rps": median([r["rps"] for r in runs]),
        "p50_ms": median([r["p50_ms"] for r in runs]),
        "p99_ms": median([r["p99_ms"] for r in runs]),
        "cpu_ms_per_request": median([r["cpu_ms_per_request"] for r in runs]),
        "errors": sum(r["errors"] for r in runs),
        "requests": sum(r["requests"] for r in runs),
        "runs": runs,
    }


def summary(results: dict, client_counts: list[int]) -> dict:
    """The figures the targets read: ratios at the most clients, p99 at 8, CPU alone, bulk."""
    runs = results["runs"]
    top = max(client_counts)
    out: dict[str, Any] = {"clients_max": top}

    def paired(a: str, b: str) -> float | None:
        # Ratios per repeat (the two ran back to back), then the median.
        if a not in runs or b not in runs:
            return None
        pairs = zip(runs[a]["runs"], runs[b]["runs"], strict=True)
        return median([x["rps"] / y["rps"] for x, y in pairs])

    ratios = {
        "validate_key_vs_demo": paired(f"validate@{top}", f"validate_demo@{top}"),
        "validate_vs_healthz": paired(f"validate@{top}", f"healthz@{top}"),
        "plan_vs_validate": paired(f"plan@{top}", f"validate@{top}"),
        "plan_demo_vs_validate_demo": paired(f"plan_demo@{top}", f"validate_demo@{top}"),
        "batched_vs_naive": paired(f"plan@{top}", f"naive@{top}"),
    }
    out.update({name: value for name, value in ratios.items() if value is not None})
    if "plan@8" in runs:
        out["p99_ms_8"] = runs["plan@8"]["p99_ms"]
    if "plan@1" in runs:
        out["cpu_ms_alone"] = runs["plan@1"]["cpu_ms_per_request"]
    out["batch_plans_per_s"] = results["plan_batch"]["plans_per_s"]
    out["rss_mib"] = max(m["rss_mib"] for m in results["memory_end"].values())
    return out


NAMES = {
    "healthz": "GET /healthz",
    "validate_demo": "POST /plan/validate, no key (demo)",
    "validate": "POST /plan/validate, key (production)",
    "plan_demo": "POST /plan, no key (demo)",
    "plan": "POST /plan, key (production)",
    "naive": "POST /plan, key, one forward per request",
}


def report(results: dict) -> str:
    """The results as the markdown of docs/benchmarks.md."""
    runs, summary = results["runs"], results["summary"]
    lines = [
        f"machine: {results['machine']['nproc']} cores ({results['machine']['cpu']}), "
        f"{conditions(results)}; load tool {results['tool']}; "
        f"models: {results['models']['source']}; seed {results['seed']}",
        "",
        "| endpoint | clients | requests/s | p50 ms | p99 ms | server CPU ms/request | errors |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    order = list(NAMES)
    for key in sorted(runs, key=lambda k: (int(k.split("@")[1]), order.index(k.split("@")[0]))):
        name, clients = key.split("@")
        r = runs[key]
        lines.append(
            f"| {NAMES[name]} | {clients} | {r['rps']:.0f} | {r['p50_ms']:.1f} | "
            f"{r['p99_ms']:.1f} | {r['cpu_ms_per_request']:.2f} | {r['errors']} |"
        )
    batch = results["plan_batch"]
    lines += [
        "",
        f"POST /plan/batch, {batch['items']} scenes new to the server, key: "
        f"{batch['plans_per_s']:.0f} plans/s "
        f"(the exchange on a kept-alive connection; "
        f"{batch.get('plans_per_s_with_client_json', 0):.0f} with the client's JSON, "
        f"{batch.get('plans_per_s_fresh_client', 0):.0f} with that and a new client each), "
        f"server CPU {batch['cpu_ms_per_plan']:.3f} ms/plan "
        f"(median of {len(batch['runs'])})",
        "",
        "| target | measured | met |",
        "|---|---:|:---:|",
    ]
    top = summary["clients_max"]
    rows = [
        ("validate_key_vs_demo", f"POST /plan/validate@{top} with a key vs without", ">=", "x"),
        ("validate_vs_healthz", f"POST /plan/validate@{top} with a key vs GET /healthz", ">=", "x"),
        ("plan_vs_validate", f"POST /plan@{top} vs POST /plan/validate@{top} (keys)", ">=", "x"),
        ("p99_ms_8", "p99 of POST /plan at 8 clients (key), ms", "<=", ""),
        ("cpu_ms_alone", "server CPU of one POST /plan alone (key), ms", "<=", ""),
        ("batch_plans_per_s", f"POST /plan/batch of {batch['items']}, plans/s", ">=", ""),
        ("batched_vs_naive", f"POST /plan@{top} micro-batched vs naive", ">=", "x"),
    ]
    for name, text, op, unit in rows:
        if name not in summary:
            continue
        value, target = summary[name], TARGETS[name]
        met = value >= target if op == ">=" else value <= target
        shown = f"{value:.2f}{unit}" if unit or value < 100 else f"{value:.0f}"
        lines.append(f"| {text} {op} {target:g}{unit} | {shown} | {'yes' if met else 'no'} |")
    if "plan_demo_vs_validate_demo" in summary:
        lines.append(
            f"\n- without a key (demo): POST /plan@{top} vs POST /plan/validate@{top}: "
            f"{summary['plan_demo_vs_validate_demo']:.2f}x"
        )
    for stage in ("memory_idle", "memory_warm", "memory_end"):
        mem = results[stage]
        lines.append(
            f"- RSS {stage.removeprefix('memory_')}: "
            + ", ".join(
                f"{n} {m['rss_mib']:.0f} MiB (peak {m['peak_rss_mib']:.0f})" for n, m in mem.items()
            )
        )
    return "\n".join(lines)
