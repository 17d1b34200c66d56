#!/usr/bin/env bash
# Issue 6's diagnostic: the real 94 g cube with the OSC gain raised to kp 3000
# (configs/cube-real-kp3000.toml), where one fingertip can slide it; vio, LCS-RL and PPO-only
# to 30 minutes of data with the paper grid's configurations (configs/paper/), 5 seeds each,
# one run at a time; then the lcsrl compare picture and table. Resumable: rerun after a kill.
# Usage: bash scripts/experiment_kp3000.sh [OUT]   (default runs/kp3000); BIN=... to reuse a build.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
OUT="${1:-runs/kp3000}"
if [ -z "${BIN:-}" ]; then
    bash scripts/setup.sh
    cargo build --release -p lcsrl
    BIN=target/release/lcsrl
fi
for method in vio lcs-rl ppo; do
    for seed in 1 2 3 4 5; do
        run="$OUT/$method/seed$seed"
        mkdir -p "$OUT/$method"
        [ -f "$run/checkpoint.json" ] && flag=--resume || flag=
        RAYON_NUM_THREADS=1 "$BIN" train --task configs/cube-real-kp3000.toml \
            --config "configs/paper/$method.toml" --seed "$seed" --out "$run" $flag --quiet > "$run.log"
        echo "$method seed $seed: $(grep '^final success' "$run.log" || true)"
    done
done
"$BIN" compare "$OUT"/*/seed? --out "$OUT/compare.png" --json "$OUT/compare.json"
