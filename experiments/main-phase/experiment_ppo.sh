#!/usr/bin/env bash
# Issue 14's main-phase experiments: for every configuration file and seed, a 30-minute
# LCS-RL run on `cube` (lcsrl train --config FILE --seed S), then its final model on 1000
# goals (lcsrl eval --goals 1000 --seed 100, the run's own bounds); and per seed the 6-minute
# violation-loss model (the same warm-up: same seed, same schedule) on the same 1000 goals with
# the trust-region bounds it planned with (VIO_CONFIG: that run's configuration, default
# experiments/main-phase/eval-first-last.toml; set it to match a configuration's [warmup]). Resumable: a cell whose eval1000.json exists is
# skipped, a killed run continues from its checkpoint. Two cells at a time, one thread each.
#
#   bash experiments/main-phase/experiment_ppo.sh OUT "1 2 3" experiments/main-phase/ppo14/A.toml experiments/main-phase/ppo14/B.toml ...
# writes OUT/<config stem>/seedS/ (run folder + eval1000.json) and OUT/vio6/seedS/.
#   bash experiments/main-phase/experiment_ppo.sh OUT summary
# prints the table: per configuration, each seed's final success on the 1000 goals, the mean,
# and each seed's gain over its own 6-minute violation-loss model (OUT/vio6).
set -euo pipefail
if [ "${2:-}" = summary ]; then
    exec python3 - "$1" <<'PY'
import glob, json, os, statistics, sys
out = sys.argv[1]
def finals(name):
    r = {}
    for f in sorted(glob.glob(f"{out}/{name}/seed*/eval1000.json")):
        r[int(f.split("/")[-2][4:])] = 100 * json.load(open(f))["success_rate"]
    return r
base = finals("vio6")
print("| configuration | seeds | final success on 1000 goals (%) | mean | gain over its 6-min vio model (points) |")
print("|---|---|---|---|---|")
for d in sorted(glob.glob(f"{out}/*/")):
    name = os.path.basename(d.rstrip("/"))
    r = finals(name)
    if not r:
        continue
    seeds = sorted(r)
    gains = " ".join(f"{r[s] - base[s]:+.1f}" for s in seeds if s in base and name != "vio6")
    print(f"| {name} | {','.join(map(str, seeds))} | {' '.join(f'{r[s]:.1f}' for s in seeds)} "
          f"| {statistics.mean(r.values()):.1f} | {gains or '—'} |")
PY
fi
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
OUT="$1"; SEEDS="$2"; shift 2
BIN="${LCSRL_BIN:-$ROOT/target/release/lcsrl}"
TASK="${TASK:-cube}"
VIO_CONFIG="${VIO_CONFIG:-$ROOT/experiments/main-phase/eval-first-last.toml}"
export RAYON_NUM_THREADS=1
cell() { # config seed
    local cfg="$1" s="$2" name dir
    if [ "$cfg" = vio6 ]; then name=vio6; else name="$(basename "$cfg" .toml)"; fi
    dir="$OUT/$name/seed$s"
    [ -f "$dir/eval1000.json" ] && return 0
    mkdir -p "$OUT/$name"
    if [ -f "$dir/checkpoint.json" ]; then
        "$BIN" train --resume --out "$dir" > "$dir.log" 2>&1
    elif [ "$cfg" = vio6 ]; then
        "$BIN" train --task "$TASK" --method vio --config "$VIO_CONFIG" \
            --seed "$s" --out "$dir" > "$dir.log" 2>&1
    else
        "$BIN" train --task "$TASK" --config "$cfg" --seed "$s" --out "$dir" > "$dir.log" 2>&1
    fi || { echo "failed: $name seed $s (see $dir.log)"; return 1; }
    "$BIN" eval --model "$dir/model.json" --task "$TASK" --goals 1000 --seed 100 \
        --json "$dir/eval1000.json.tmp" >> "$dir.log" 2>&1 \
        || { echo "failed: eval of $name seed $s (see $dir.log)"; return 1; }
    mv "$dir/eval1000.json.tmp" "$dir/eval1000.json"
    echo "done $name seed $s: $(grep -o '"success_rate": *[0-9.]*' "$dir/eval1000.json" | head -1)"
}
export -f cell; export OUT BIN TASK ROOT VIO_CONFIG
jobs=()
for c in "$@"; do for s in $SEEDS; do jobs+=("$c $s"); done; done
printf '%s\n' "${jobs[@]}" | xargs -P "${JOBS:-2}" -L 1 bash -c 'cell "$0" "$1"'
