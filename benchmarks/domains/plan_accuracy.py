"""Sequence accuracy of a running service's POST /plan on labeled JSONL rows (any domain).

    python benchmarks/domains/plan_accuracy.py --url http://127.0.0.1:8000 --key KEY \
        /tmp/garden/test.jsonl /tmp/garden/test_unseen.jsonl

Each row (the `aogplan import scenes` format, with its `plan`) is sent as its own POST /plan
(the default decoder), as a robot would; the answer's plan is compared step by step with the
row's. Prints, per file: rows, sequence accuracy, valid parses, and every non-200 answer.
Nothing is random here (the seed of the data is the generator's).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import httpx


def score(client: httpx.Client, path: Path) -> dict[str, float | int]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    right = valid = errors = 0
    for row in rows:
        response = client.post("/plan", json={"task": row["task"], "scene": row["scene"]})
        if response.status_code != 200:
            errors += 1
            print(f"  {row['id']}: HTTP {response.status_code} {response.text[:200]}")
            continue
        body = response.json()
        plan = [f"{s['action']}({s['object']})" for s in body["plan"]]
        right += plan == row["plan"]
        valid += bool(body["valid_parse"])
    n = len(rows)
    return {"rows": n, "sequence_accuracy": right / n, "valid_parses": valid / n, "errors": errors}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", type=Path, nargs="+")
    parser.add_argument("--url", default="http://127.0.0.1:8000")
    parser.add_argument("--key", default="", help="an API key of scope plan")
    args = parser.parse_args(argv)
    headers = {"Authorization": f"Bearer {args.key}"} if args.key else {}
    with httpx.Client(base_url=args.url, headers=headers, timeout=60) as client:
        for path in args.files:
            result = score(client, path)
            print(
                f"{path.name}: {result['rows']} rows, sequence accuracy "
                f"{100 * result['sequence_accuracy']:.1f}%, valid parses "
                f"{100 * result['valid_parses']:.1f}%, {result['errors']} errors"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
