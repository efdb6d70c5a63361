#!/usr/bin/env bash
# Refresh this folder from a runs directory: compact copies of the finished `quick` runs
# (no checkpoints or buffers), then the tables and figures made from those copies only.
#   docs/results/quick/update.sh [RUNS_DIR]      (default: runs)
set -euo pipefail
RUNS="${1:-runs}"
HERE="$(cd "$(dirname "$0")" && pwd)"
cd "$HERE/../../.."
PY="${PYTHON:-.venv/bin/python}"
OUT="docs/results/quick"
"$PY" -m ifig_bench export --runs-dir "$RUNS" --to "$OUT/runs" --preset quick
"$PY" -m ifig_bench table --runs-dir "$OUT/runs" --preset quick --output "$OUT/tables.md"
"$PY" -m ifig_bench table --runs-dir "$OUT/runs" --preset quick --format csv --output "$OUT/tables.csv"
"$PY" -m ifig_bench plot --runs-dir "$OUT/runs" --preset quick --output "$OUT/figures"
# the runner's wall-clock estimates (ifig_bench/experiment/estimates.py) from the same copies
"$PY" -m ifig_bench.experiment.estimates "$OUT/runs"
