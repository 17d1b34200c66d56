"""Success of an evaluation by goal direction, from `lcsrl eval ... --episodes FILE.jsonl`
(one episode per line: goal [x, y, yaw], success): per goal quadrant, sign of the yaw and
distance. Usage: python3 experiments/untouched-seeds/fail_by_direction.py FILE.jsonl [FILE.jsonl ...]"""
import json, math, sys

for path in sys.argv[1:]:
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
    print("  distance < 3 / 3-6 / >= 6 cm:", rate(lambda e: r(e) < 0.03),
          rate(lambda e: 0.03 <= r(e) < 0.06), rate(lambda e: r(e) >= 0.06))
