#!/usr/bin/env bash
# Set up (idempotent), build, and run the main job on the embedded default task.
# The main job is the command line below; change it here (the README calls this script).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh

OUT="${OUT:-runs/quickstart}"
MAIN_JOB=(rollout --task cube --policy push --seed 7 --out "$OUT")

cargo run --release -p lcsrl -- "${MAIN_JOB[@]}"
echo "quickstart: done; see $OUT/"
