#!/usr/bin/env bash
# Transfer from the cube's model at the end of its warm-up (6 minutes: models/iter_035.json of
# the grid's cube cell) instead of its final model, for one object, 5 seeds, two at a time on
# one thread each, each final model on 1000 goals (docs/results.md, issue 14's fourteenth round).
# Resumable: a seed whose eval1000.json exists is skipped.
#
#   bash experiments/main-phase/transfer_from_warmup.sh GRID TASK OUT     # e.g. runs/paper8 fish-can runs/xfer14
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
GRID="$1"; TASK="$2"; OUT="$3"
export GRID TASK OUT RAYON_NUM_THREADS=1 BIN="${LCSRL_BIN:-target/release/lcsrl}"
cell() {
  local s=$1 d="$OUT/$TASK-from-cube6/seed$1"
  [ -f "$d/eval1000.json" ] && return 0
  mkdir -p "$(dirname "$d")"
  "$BIN" train --task "$TASK" --config configs/paper/lcs-rl.toml \
      --init-model "$GRID/cube/lcs-rl/seed$s/models/iter_035.json" --seed "$s" --out "$d" > "$d.log" 2>&1
  "$BIN" eval --model "$d/model.json" --task "$TASK" --goals 1000 --seed 100 --json "$d/eval1000.json" >> "$d.log" 2>&1
  echo "done seed $s: $(grep -o '"success_rate": *[0-9.]*' "$d/eval1000.json")"
}
export -f cell
printf '%s\n' 1 2 3 4 5 | xargs -P 2 -I{} bash -c 'cell {}'
