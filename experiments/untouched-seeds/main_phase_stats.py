"""Per grid folder, over the given seeds of one task and method: the mean success curve on the
runs' own fixed goals (minutes of data: %), and the medians over every iteration of the chosen
gradient norms of metrics.jsonl (L_vio's and L_PPO's per block). Usage: python3
experiments/untouched-seeds/main_phase_stats.py [--task wrench] [--method lcs-rl]
[--keys grad_norm_vio,grad_norm_d] --seeds 111-115 DIR [DIR ...]"""
import argparse, json, statistics

ap = argparse.ArgumentParser()
ap.add_argument("--task", default="wrench")
ap.add_argument("--method", default="lcs-rl")
ap.add_argument("--keys", default="grad_norm_vio,grad_norm_d")
ap.add_argument("--seeds", required=True, help="a range a-b or a comma list")
ap.add_argument("dirs", nargs="+")
args = ap.parse_args()
if "-" in args.seeds:
    a, b = map(int, args.seeds.split("-"))
    seeds = list(range(a, b + 1))
else:
    seeds = [int(s) for s in args.seeds.split(",")]

for d in args.dirs:
    curves, values = [], {k: [] for k in args.keys.split(",")}
    for s in seeds:
        rows = [json.loads(l) for l in open(f"{d}/{args.task}/{args.method}/seed{s}/metrics.jsonl")]
        curves.append([(m["minutes_of_data"], m["success_rate"]) for m in rows if m.get("success_rate") is not None])
        for k in values:
            values[k] += [m[k] for m in rows if m.get(k) is not None]
    n = min(len(c) for c in curves)
    curve = " ".join(f"{curves[0][i][0]:.0f}:{100 * statistics.mean(c[i][1] for c in curves):.1f}" for i in range(n))
    med = " ".join(f"{k} {statistics.median(v):.4g}" for k, v in values.items() if v)
    print(f"{d}\n  mean curve (min:%): {curve}\n  medians: {med}")
