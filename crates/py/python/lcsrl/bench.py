"""Benchmarks of the Python package against the Rust code it calls: ``python -m lcsrl.bench``.

Prints a table and writes JSON (``--json FILE``). Each row times the same work both ways,
interleaved in rounds (Rust block, Python block, ...) so that a machine loaded by other jobs
slows both alike; medians over all rounds, and their ratio or difference:

- ``env.step``: one TriFinger control step (``trifinger::Env::step``), Rust (timed by
  ``Instant`` around each call, as ``lcsrl bench env``) against ``RawEnv.step_tuple``,
  ``TriFingerEnv.step`` (the Gymnasium environment, goal-conditioned dict observation) and a
  ``gym.make`` environment (with Gymnasium's wrappers), timed by ``time.perf_counter`` around
  each call, on the same seeds and the same (push policy) actions;
- the vector environment: steps per second of ``TriFingerVectorEnv`` with 2 workers against
  1 (and the Rust loop alone);
- the MPC: one warm-started LCS-MPC solve (``MpcPolicy::solve`` on a learned model along its
  own closed-loop states), Rust against ``Mpc.solve``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import gymnasium as gym

from . import _lcsrl
from ._lcsrl import Lcs, Mpc, RawEnv, ScriptedPolicy, Task
from .envs import TriFingerEnv, TriFingerVectorEnv, env_id

ROOT = Path(__file__).resolve().parents[4]
DEFAULT_MODEL = ROOT / "crates" / "lcsrl" / "fixtures" / "bench" / "cube-lcsrl-seed1.model.json"


def _push_actions(task: Task, seeds: list[int]) -> np.ndarray:
    """The push policy's actions on episodes from `seeds`, (len(seeds)·episode_len, 6)."""
    env = RawEnv(task)
    out = []
    for s in seeds:
        pol = ScriptedPolicy(task, "push", s)
        x = env.reset(s)
        g = env.goal
        for _ in range(task.episode_len):
            u = pol.act(x, g)
            x = env.step_tuple(u)[0]
            out.append(u)
    return np.array(out)


def _timed_steps(step, reset, seeds, actions, length):
    t = []
    pc = time.perf_counter
    for e, s in enumerate(seeds):
        reset(s)
        for u in actions[e * length:(e + 1) * length]:
            t0 = pc()
            out = step(u)
            t1 = pc()  # the result is dropped after the timing, as Rust's is
            t.append((t1 - t0) * 1e3)
            del out
    return t


def bench_env(task_name: str, rounds: int, episodes: int) -> dict:
    task = Task(task_name)
    length = task.episode_len
    raw = RawEnv(task)
    gymenv = TriFingerEnv(task, actions="metric")
    made = gym.make(env_id(task_name), actions="metric") if task_name in Task.builtin_names() else None
    times: dict[str, list[float]] = {"rust": [], "python_raw": [], "python_gym": [], "python_gym_make": []}
    for r in range(rounds):
        seeds = [1000 * r + e for e in range(episodes)]
        acts = _push_actions(task, seeds)
        for e, s in enumerate(seeds):  # one episode of each, in turn
            a = acts[e * length:(e + 1) * length]
            times["rust"] += list(_lcsrl.env_steps_ms(task, s, a))
            times["python_raw"] += _timed_steps(raw.step_tuple, lambda s: raw.reset(s), [s], a, length)
            times["python_gym"] += _timed_steps(gymenv.step, lambda s: gymenv.reset(seed=s), [s], a, length)
            if made is not None:
                times["python_gym_make"] += _timed_steps(made.step, lambda s: made.reset(seed=s), [s], a, length)
    med = {k: float(np.median(v)) for k, v in times.items() if v}
    return {
        "task": task.name,
        "steps_per_variant": len(times["rust"]),
        "median_ms": med,
        "p90_ms": {k: float(np.percentile(v, 90)) for k, v in times.items() if v},
        "overhead_vs_rust": {k: med[k] / med["rust"] - 1.0 for k in med if k != "rust"},
        "overhead_us": {k: 1e3 * (med[k] - med["rust"]) for k in med if k != "rust"},
    }


def _worker_cpu_s() -> dict[str, float]:
    """CPU seconds of this process's vector-env worker threads (Linux /proc; else empty)."""
    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    try:
        for t in os.listdir("/proc/self/task"):
            comm = Path(f"/proc/self/task/{t}/comm").read_text().strip()
            if comm.startswith("lcsrl-env-"):
                f = Path(f"/proc/self/task/{t}/stat").read_text().rsplit(")", 1)[1].split()
                out[f"{comm}/{t}"] = (int(f[11]) + int(f[12])) / tick
    except OSError:
        pass
    return out


def bench_vec(task_name: str, rounds: int, steps: int, num_envs: int) -> dict:
    task = Task(task_name)
    envs = {w: TriFingerVectorEnv(task, num_envs=num_envs, workers=w) for w in (1, 2)}
    zeros = np.zeros((num_envs, 6))
    sps: dict[str, list[float]] = {
        "python_w1": [], "python_w2": [], "rust_w1": [], "rust_w2": [], "rust_install_w2": []
    }
    cpu: dict[str, list[float]] = {"python_w1": [], "python_w2": []}
    for r in range(rounds):
        for w, venv in envs.items():
            venv.reset(seed=100 * r)
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(steps):
                venv.step(zeros)
            wall = time.perf_counter() - t0
            sps[f"python_w{w}"].append(num_envs * steps / wall)
            # CPU seconds of this process per wall second: up to `w` when its threads all run.
            cpu[f"python_w{w}"].append((time.process_time() - c0) / wall)
            wall = _lcsrl.vec_steps_s(task, num_envs, w, steps)
            sps[f"rust_w{w}"].append(num_envs * steps / wall)
            if w == 2:
                # the scheme before (rayon's install from the caller), side by side
                wall = _lcsrl.vec_steps_s(task, num_envs, w, steps, install=True)
                sps["rust_install_w2"].append(num_envs * steps / wall)
    med = {k: float(np.median(v)) for k, v in sps.items()}
    return {
        "task": task.name,
        "worker_thread_cpu_s": _worker_cpu_s(),
        "num_envs": num_envs,
        "steps_per_round": steps,
        "rounds": rounds,
        "median_env_steps_per_s": med,
        "speedup_2_workers_python": med["python_w2"] / med["python_w1"],
        "speedup_2_workers_rust": med["rust_w2"] / med["rust_w1"],
        "speedup_2_workers_rust_install": med["rust_install_w2"] / med["rust_w1"],
        "median_cpu_per_wall": {k: float(np.median(v)) for k, v in cpu.items()},
        "cpu_count": os.cpu_count(),
    }


def bench_mpc(model_path: Path, rounds: int, episodes: int) -> dict:
    model = Lcs.load(model_path)
    task = Task("cube")
    mpc = Mpc(model, task)
    # The model's own closed-loop states (warm-started solves, as in training and eval).
    env = TriFingerEnv(task, actions="metric")
    states, goals, resets = [], [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=500 + e)
        mpc.reset()
        for k in range(task.episode_len):
            states.append(obs["observation"]), goals.append(obs["desired_goal"]), resets.append(k == 0)
            obs, *_ = env.step(mpc.act(obs["observation"], obs["desired_goal"]))
    states, goals = np.array(states), np.array(goals)
    length = task.episode_len
    t_rust: list[float] = []
    t_py: list[float] = []
    t_act: list[float] = []
    pc = time.perf_counter
    for _ in range(rounds):
        for e in range(episodes):  # one episode of each, in turn
            sl = slice(e * length, (e + 1) * length)
            t_rust += list(_lcsrl.mpc_solves_ms(mpc, states[sl], goals[sl], resets[sl]))
            mpc.reset()
            for x, g in zip(states[sl], goals[sl]):
                t0 = pc()
                sol = mpc.solve(x, g)
                t1 = pc()  # the solution is kept past the timing, as Rust's is
                t_py.append((t1 - t0) * 1e3)
                del sol
            mpc.reset()
            for x, g in zip(states[sl], goals[sl]):
                t0 = pc()
                u = mpc.act(x, g)
                t1 = pc()
                t_act.append((t1 - t0) * 1e3)
                del u
    mr, mp, ma = (float(np.median(t)) for t in (t_rust, t_py, t_act))
    return {
        "model": str(model_path),
        "solves_per_variant": len(t_rust),
        "median_ms": {"rust": mr, "python_solve": mp, "python_act": ma},
        "p90_ms": {k: float(np.percentile(t, 90)) for k, t in
                   (("rust", t_rust), ("python_solve", t_py), ("python_act", t_act))},
        "overhead_us": {"python_solve": 1e3 * (mp - mr), "python_act": 1e3 * (ma - mr)},
    }


def _table(res: dict) -> str:
    e, v, m = res["env"], res["vec"], res["mpc"]
    lines = [
        f"lcsrl.bench: {e['task']}, {e['steps_per_variant']} env steps, {m['solves_per_variant']} MPC solves per variant, interleaved; load average {res['loadavg']}",
        f"{'quantity':<44} {'median':>12} {'vs Rust':>16}",
        f"{'env.step Rust (ms)':<44} {e['median_ms']['rust']:>12.4f} {'':>16}",
    ]
    for k, label in [("python_raw", "RawEnv.step_tuple"), ("python_gym", "TriFingerEnv.step"),
                     ("python_gym_make", "gym.make(...).step (wrappers)")]:
        if k in e["median_ms"]:
            lines.append(f"{label + ' (ms)':<44} {e['median_ms'][k]:>12.4f} {100 * e['overhead_vs_rust'][k]:>+14.2f} %")
    for w in (1, 2):
        label = "vector env, %d envs, %d worker(s) (steps/s)" % (v["num_envs"], w)
        sps = v["median_env_steps_per_s"]["python_w%d" % w]
        lines.append(f"{label:<44} {sps:>12.0f}")
    lines.append(f"{'  speedup of 2 workers (Python)':<44} {v['speedup_2_workers_python']:>12.2f}x")
    c = v["median_cpu_per_wall"]
    lines.append(f"{'  CPU s per wall s, 1 / 2 workers':<44} {c['python_w1']:>6.2f} / {c['python_w2']:.2f}")
    lines.append(f"{'  speedup of 2 workers (Rust loop alone)':<44} {v['speedup_2_workers_rust']:>12.2f}x")
    lines.append(f"{'  the same, rayon install (the scheme before)':<44} {v['speedup_2_workers_rust_install']:>12.2f}x")
    lines.append(f"{'MPC solve Rust (ms)':<44} {m['median_ms']['rust']:>12.4f}")
    lines.append(f"{'Mpc.solve from Python (ms)':<44} {m['median_ms']['python_solve']:>12.4f} {m['overhead_us']['python_solve']:>+13.1f} us")
    lines.append(f"{'Mpc.act from Python (ms)':<44} {m['median_ms']['python_act']:>12.4f} {m['overhead_us']['python_act']:>+13.1f} us")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lcsrl.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="cube")
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL, help="a learned model.json for the MPC rows")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds per row")
    ap.add_argument("--episodes", type=int, default=4, help="episodes per round (env and MPC rows)")
    ap.add_argument("--vec-steps", type=int, default=100, help="vector-env steps per round")
    ap.add_argument("--num-envs", type=int, default=8, help="environments of the vector env")
    ap.add_argument("--json", type=Path, help="write the results to this file")
    a = ap.parse_args(argv)
    if not a.model.is_file():
        ap.error(f"--model {a.model}: no such file (the default is the fixture of a source checkout; "
                 "pass a learned model.json)")
    res = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "loadavg": [round(x, 2) for x in os.getloadavg()],
        "env": bench_env(a.task, a.rounds, a.episodes),
        "vec": bench_vec(a.task, a.rounds, a.vec_steps, a.num_envs),
        "mpc": bench_mpc(a.model, a.rounds, a.episodes),
    }
    res["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    print(_table(res))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(res, indent=2))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
