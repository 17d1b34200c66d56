"""Table I on 1000 goals from DIR/*/*/seed*/eval1000.json (DIR default runs/paper5; made by
scripts/table1_eval.sh):
per task and method, each seed's final success, the mean and the 95% t half-width."""
import glob, json, statistics, sys
T = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571}
root = sys.argv[1] if len(sys.argv) > 1 else "runs/paper5"
rows = {}
for f in sorted(glob.glob(f"{root}/*/*/seed*/eval1000.json")):
    task, method, seed = f.split("/")[-4:-1]
    rows.setdefault((task, method), []).append((int(seed[4:]), 100 * json.load(open(f))["success_rate"]))
order = ["cube", "sugar-box", "fish-can", "mug", "wrench", "clamp", "banana"]
print("| task | method | seeds: final success on 1000 goals (%) | mean ± 95% t |")
print("|---|---|---|---|")
for (task, method), v in sorted(rows.items(), key=lambda kv: (order.index(kv[0][0]) if kv[0][0] in order else 99, kv[0][1])):
    v.sort()
    xs = [x for _, x in v]
    m = statistics.mean(xs)
    h = T.get(len(xs) - 1, 1.96) * statistics.stdev(xs) / len(xs) ** 0.5 if len(xs) > 1 else 0.0
    print(f"| {task} | {method} | {' '.join(f'{x:.1f}' for x in xs)} ({','.join(str(s) for s, _ in v)}) | {m:.1f} ± {h:.1f} |")
