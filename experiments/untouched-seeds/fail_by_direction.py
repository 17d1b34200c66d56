"""Success of an evaluation by goal direction, from `lcsrl eval ... --episodes FILE.jsonl`
(one episode per line: goal [x, y, yaw], success, final_pos_err, final_yaw_err): per goal
quadrant, sign and size of the goal's yaw and distance, and how the failures miss (the
position beyond success_pos, the yaw beyond success_yaw, or both; the paper's 2 cm and 0.2 rad
unless given), and how far the object turns toward large yaw goals (|yaw| >= 0.35 rad): the
median over those episodes of (yaw_T - yaw_0) / (goal yaw - yaw_0), 0 for an object that does
not turn, 1 for a turn completed. Usage: python3 experiments/untouched-seeds/fail_by_direction.py
[--pos 0.02] [--yaw 0.2] FILE.jsonl [FILE.jsonl ...]"""
import argparse, json, math, statistics

ap = argparse.ArgumentParser()
ap.add_argument("--pos", type=float, default=0.02)
ap.add_argument("--yaw", type=float, default=0.2)
ap.add_argument("files", nargs="+")
args = ap.parse_args()

for path in args.files:
    eps = [json.loads(l) for l in open(path)]

    def rate(f):
        sel = [e for e in eps if f(e)]
        return f"{100 * sum(e['success'] for e in sel) / max(1, len(sel)):.0f}% ({len(sel)})"

    g = lambda e: e["goal"]
    r = lambda e: math.hypot(g(e)[0], g(e)[1])
    print(f"{path}: all {rate(lambda e: True)}")
    print("  quadrant ++ / -+ / -- / +-:",
          rate(lambda e: g(e)[0] > 0 and g(e)[1] > 0), rate(lambda e: g(e)[0] < 0 and g(e)[1] > 0),
          rate(lambda e: g(e)[0] < 0 and g(e)[1] < 0), rate(lambda e: g(e)[0] > 0 and g(e)[1] < 0))
    print("  yaw > 0 / < 0:", rate(lambda e: g(e)[2] > 0), rate(lambda e: g(e)[2] < 0))
    print("  |yaw| < 0.2 / 0.2-0.35 / >= 0.35 rad:", rate(lambda e: abs(g(e)[2]) < 0.2),
          rate(lambda e: 0.2 <= abs(g(e)[2]) < 0.35), rate(lambda e: abs(g(e)[2]) >= 0.35))
    print("  distance < 3 / 3-6 / >= 6 cm:", rate(lambda e: r(e) < 0.03),
          rate(lambda e: 0.03 <= r(e) < 0.06), rate(lambda e: r(e) >= 0.06))
    if eps and "final_pos_err" in eps[0]:
        fails = [e for e in eps if not e["success"]]
        pos = lambda e: e["final_pos_err"] > args.pos
        yaw = lambda e: abs(e["final_yaw_err"]) > args.yaw
        print("  failures: position only / yaw only / both:",
              sum(1 for e in fails if pos(e) and not yaw(e)),
              sum(1 for e in fails if yaw(e) and not pos(e)),
              sum(1 for e in fails if pos(e) and yaw(e)))
        big = [e for e in eps if abs(g(e)[2]) >= 0.35 and "states" in e]
        if big:
            frac = [(e["states"][-1][2] - e["states"][0][2]) / (g(e)[2] - e["states"][0][2]) for e in big]
            print(f"  turn toward |yaw| >= 0.35 rad goals: median fraction {statistics.median(frac):.2f} ({len(big)})")
