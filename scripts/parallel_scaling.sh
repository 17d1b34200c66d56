#!/usr/bin/env bash
# How much two cores of this machine give over one on the environment's own work: the same
# `lcsrl bench env` (one control step of the push policy, median ms) once alone, then twice at
# the same time (two processes, nothing shared), each ROUNDS times, interleaved. The ratio
# 2 × alone / together is the most any parallel stepping of independent environments can reach
# here (issue 18's vector environment). Run it on an otherwise idle machine.
#
#   bash scripts/parallel_scaling.sh [ROUNDS] [OUT.json]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${LCSRL_BIN:-$ROOT/target/release/lcsrl}"
ROUNDS="${1:-3}"
OUT="${2:-$ROOT/runs/parallel_scaling.json}"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
export RAYON_NUM_THREADS=1
for r in $(seq 1 "$ROUNDS"); do
    "$BIN" bench env --steps 4000 --seed "$r" --json "$TMP/alone$r.json" > /dev/null
    "$BIN" bench env --steps 4000 --seed "$r" --json "$TMP/a$r.json" > /dev/null &
    "$BIN" bench env --steps 4000 --seed "$r" --json "$TMP/b$r.json" > /dev/null &
    wait
done
mkdir -p "$(dirname "$OUT")"
python3 - "$TMP" "$ROUNDS" "$OUT" "$(nproc)" "$(cat /proc/loadavg)" <<'PY'
import json, statistics, sys
tmp, rounds, out, ncpu, load = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
def med(f):
    d = json.load(open(f))
    return d["median_ms"]
alone = [med(f"{tmp}/alone{r}.json") for r in range(1, rounds + 1)]
together = [med(f"{tmp}/{s}{r}.json") for r in range(1, rounds + 1) for s in "ab"]
a, t = statistics.median(alone), statistics.median(together)
res = {"cpus": ncpu, "loadavg_after": load, "alone_median_ms": alone,
       "together_median_ms": together, "speedup_two_processes": 2 * a / t}
json.dump(res, open(out, "w"), indent=1)
print(f"one control step alone      {a:.4f} ms (median of {rounds} runs' medians)")
print(f"two at the same time        {t:.4f} ms (median of {2 * rounds})")
print(f"two cores give              {2 * a / t:.2f}x one core's throughput")
print(f"written                     {out}")
PY
