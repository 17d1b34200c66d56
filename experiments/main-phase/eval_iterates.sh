#!/usr/bin/env bash
# Issue 14: how much do a warm-up's last iterates differ within the robot's bounds? Iterations
# 30..35 of the default warm-up runs (runs/ppo15/vio6/seedS/models/iter_0NN.json, made by
# experiments/main-phase/experiment_ppo.sh ... vio6) on 1000 goals with the robot's ±15 mm
# (runs/robot-bounds.json, see docs/results.md); results in runs/ppo17-select/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
BIN="${LCSRL_BIN:-target/release/lcsrl}"
mkdir -p runs/ppo17-select
for s in 1 2 3 4 5; do for i in 30 31 32 33 34 35; do
  out=runs/ppo17-select/seed$s-iter$i.json
  [ -f "$out" ] && continue
  RAYON_NUM_THREADS=1 "$BIN" eval --model runs/ppo15/vio6/seed$s/models/iter_0$i.json --task cube \
    --bounds runs/robot-bounds.json --goals 1000 --seed 100 --json "$out" > /dev/null
  echo "seed $s iter $i: $(python3 -c "import json;print(json.load(open('$out'))['success_rate'])")"
done; done
