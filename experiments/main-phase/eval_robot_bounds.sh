#!/usr/bin/env bash
# Issue 14's predictor of a run's end: each 6-minute warm-up model of OUT/vio6/seedS (made by
# experiments/main-phase/experiment_ppo.sh) on the same 1000 goals within the robot's bounds (±15 mm, the
# bounds LCS-RL's main phase plans with) instead of its trust region; OUT/vio6/seedS/
# eval1000-robot.json, resumable; then one line: the seeds' success (%) and their mean.
#
#   bash experiments/main-phase/eval_robot_bounds.sh runs/ppo18-mir
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
OUT="$1"
BIN="${LCSRL_BIN:-$ROOT/target/release/lcsrl}"
TASK="${TASK:-cube}"
BOUNDS="$(mktemp --suffix=.json)"
trap 'rm -f "$BOUNDS"' EXIT
echo '{"lo":[-0.015,-0.015,-0.015,-0.015,-0.015,-0.015],"hi":[0.015,0.015,0.015,0.015,0.015,0.015]}' > "$BOUNDS"
for d in "$OUT"/vio6/seed*/; do
    f="$d/eval1000-robot.json"
    [ -f "$f" ] && continue
    RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}" "$BIN" eval --model "$d/model.json" --task "$TASK" \
        --bounds "$BOUNDS" --goals 1000 --seed 100 --json "$f.tmp" > /dev/null
    mv "$f.tmp" "$f"
done
python3 - "$OUT" <<'PY'
import glob, json, statistics, sys
r = {int(f.split("/")[-2][4:]): 100 * json.load(open(f))["success_rate"]
     for f in glob.glob(f"{sys.argv[1]}/vio6/seed*/eval1000-robot.json")}
s = sorted(r)
print(f"{sys.argv[1]}: 6-minute models within the robot's bounds, seeds {','.join(map(str, s))}: "
      f"{' '.join(f'{r[k]:.1f}' for k in s)} (mean {statistics.mean(r.values()):.1f})")
PY
