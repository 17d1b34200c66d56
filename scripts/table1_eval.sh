#!/usr/bin/env bash
# Table I on 1000 goals: each finished cell of an experiment folder (default runs/paper5)
# evaluated with its final model (lcsrl eval --goals 1000 --seed 100: the run's own task, MPC
# settings and bounds), written beside it as eval1000.json; resumable (evaluated cells are
# skipped). Then: python3 scripts/table1_summary.py DIR. EVAL_THREADS (default 1): each
# evaluation's rayon threads (the numbers do not depend on it).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
DIR="${1:-runs/paper5}"
BIN="${LCSRL_BIN:-target/release/lcsrl}"
for d in "$DIR"/*/*/seed*; do
  [ -f "$d/model.json" ] && [ ! -f "$d/eval1000.json" ] || continue
  grep -q "^final success" "$d/train.log" 2>/dev/null || continue   # finished cells only
  RAYON_NUM_THREADS="${EVAL_THREADS:-1}" "$BIN" eval --model "$d/model.json" --goals 1000 --seed 100 --json "$d/eval1000.json" > /dev/null
  echo "$d $(python3 -c "import json;print(json.load(open('$d/eval1000.json'))['success_rate'])")"
done
