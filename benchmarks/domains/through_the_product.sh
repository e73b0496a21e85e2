#!/bin/bash
# A domain benchmark through the product only (docs/domains.md): install the domain folder,
# import train/val/pool, run the pipeline with default settings, serve, and score every test
# row by POST /plan.
#   benchmarks/domains/through_the_product.sh DOMAIN_DIR SPLITS_DIR DATA_DIR [PORT]
# e.g. python benchmarks/domains/garden/generate.py --seed 0 --out /tmp/garden-data
#      benchmarks/domains/through_the_product.sh benchmarks/domains/garden /tmp/garden-data /tmp/garden-svc
set -euo pipefail
DOMAIN=$1 SPLITS=$2 DATA=$3 PORT=${4:-8765}
HERE=$(cd "$(dirname "$0")" && pwd)
AOGPLAN=${AOGPLAN:-aogplan}
PYTHON=${PYTHON:-python}
export AOGPLAN_DATA_DIR=$DATA
if [ -e "$DATA" ]; then echo "$DATA exists: give a fresh data directory" >&2; exit 2; fi
$AOGPLAN domain install "$DOMAIN"
for split in train val pool; do $AOGPLAN import scenes "$SPLITS/$split.jsonl"; done
start=$(date +%s)
$AOGPLAN jobs run pipeline --local 2>&1 | grep -v '^\['
echo "pipeline: $(( $(date +%s) - start )) s wall"
KEY=$($AOGPLAN keys create --scope plan --name benchmark)
$AOGPLAN serve --domain "$DOMAIN" --port "$PORT" > "$DATA/serve.log" 2>&1 &
SERVER=$!
trap 'kill $SERVER' EXIT
for _ in $(seq 1 180); do curl -sf "localhost:$PORT/readyz" > /dev/null && break; sleep 1; done
files=()
for split in test test_unseen; do [ -f "$SPLITS/$split.jsonl" ] && files+=("$SPLITS/$split.jsonl"); done
$PYTHON "$HERE/plan_accuracy.py" --url "http://127.0.0.1:$PORT" --key "$KEY" "${files[@]}"
