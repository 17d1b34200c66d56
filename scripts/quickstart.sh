#!/usr/bin/env bash
# Set up (idempotent), build, and run the main job on the embedded default task.
# The main job is the command line below; change it here (the README calls this script).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh

OUT="${OUT:-runs/quickstart}"
# A short violation-loss training run on the cube (configs/quickstart.toml: Algorithm 1 cut to
# 12 iterations, about 2 minutes of data); a second call finds the finished run and resumes it.
MAIN_JOB=(train --config configs/quickstart.toml --out "$OUT")
if [ -f "$OUT/checkpoint.json" ]; then MAIN_JOB+=(--resume); fi

cargo run --release -p lcsrl -- "${MAIN_JOB[@]}"
echo "quickstart: done; the learning curve is $OUT/curve.png (metrics: $OUT/metrics.jsonl)"
