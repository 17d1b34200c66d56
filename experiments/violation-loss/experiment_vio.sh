#!/usr/bin/env bash
# Issue 5's experiment: the violation-loss method (Algorithm 1, Jin & Posa) on `cube` (paper
# cost weights) and `cube-jp` (Jin & Posa's code's weights), 3 seeds, 6 minutes of data each,
# every model then evaluated on 1000 goals; and `cube-real` continued to 30 minutes of data.
# Usage: bash experiments/violation-loss/experiment_vio.sh [OUT]   (default runs/exp-vio); BIN=... to reuse a build.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
OUT="${1:-runs/exp-vio}"
if [ -z "${BIN:-}" ]; then
    bash scripts/setup.sh
    cargo build --release -p lcsrl
    BIN=target/release/lcsrl
fi
mkdir -p "$OUT"
for task in cube cube-jp; do
    for seed in 1 2 3; do
        run="$OUT/$task-s$seed"
        [ -f "$run/checkpoint.json" ] && flag=--resume || flag=
        /usr/bin/time -f "%e" -o "$run.wall" "$BIN" train --task "$task" --method vio --seed "$seed" --out "$run" $flag --quiet > "$run.log"
        /usr/bin/time -f "%e" -o "$run.eval.wall" "$BIN" eval --model "$run/model.json" --task "$task" --goals 1000 --seed 100 --json "$run/eval1000.json" > "$run.eval.log"
        echo "$task seed $seed: train $(cat "$run.wall") s wall; $(grep '^success' "$run.eval.log"); eval $(cat "$run.eval.wall") s wall"
    done
    "$BIN" compare "$OUT/$task"-s? --out "$OUT/$task.png" --json "$OUT/$task.json"
done
run="$OUT/cube-real-30min-s1"
[ -f "$run/checkpoint.json" ] && flag=--resume || flag=
/usr/bin/time -f "%e" -o "$run.wall" "$BIN" train --config configs/cube-real-30min.toml --seed 1 --out "$run" $flag --quiet > "$run.log"
echo "cube-real 30 min seed 1: train $(cat "$run.wall") s wall"
"$BIN" compare "$run" --out "$OUT/cube-real-30min.png" --json "$OUT/cube-real-30min.json"
