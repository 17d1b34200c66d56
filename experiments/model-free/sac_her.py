"""A model-free row for issue 42: SAC + HER (Stable-Baselines3, its defaults) on a TriFinger
task through lcsrl's SB3 adapter, trained on a budget of environment steps (18 000 = LCS-RL's
30 minutes of data, 0.1 s a step), each final policy evaluated deterministically on the 1000
episodes of ``lcsrl eval --goals 1000 --seed 100`` (``lcsrl.evaluation_set``: the same
starts and goals as LCS-RL's Table I). Resumable: a seed whose JSON exists is skipped.

    PYTHONPATH=crates/py/python python experiments/model-free/sac_her.py --seeds 1 2 3 \
        --steps 18000 --out runs/sac-her        # needs Stable-Baselines3 (pip install 'lcsrl[sb3]')

One JSON per seed (OUT/seedS.json): success rate, steps, wall and CPU seconds, the
success curve of SB3's training episodes. Nothing here is tuned: SB3's SAC defaults, one
environment (one gradient step per environment step), HER with the dense reward's infos.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.vec_env import VecMonitor

import lcsrl
from lcsrl.sb3 import TriFingerSB3VecEnv


def evaluate(model, task: str, goals: int, seed: int) -> float:
    env = lcsrl.TriFingerEnv(task)
    wins = 0
    for s, g in lcsrl.evaluation_set(task, goals, seed):
        obs, _ = env.reset(seed=s, options={"goal": g})
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, _, done, info = env.step(action)
        wins += int(info["success"])
    return wins / goals


def new_sac(env, seed: int) -> SAC:
    """SB3's SAC with its defaults and HER's replay buffer (the dense reward needs the infos)."""
    return SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"copy_info_dict": True},
        seed=seed,
        verbose=0,
    )


def checkpointed(a, seed: int, out: Path) -> None:
    """Trains one seed to ``a.steps`` in chunks of ``a.eval_every`` steps, evaluating after each
    chunk on ``a.curve_goals`` goals of goal set 100 and saving the model, its replay buffer and
    the curve (OUT/TASK-seedS-curve/): a killed run resumes from its last chunk (the episode in
    progress then restarts). The last chunk's policy is also evaluated on ``a.goals`` goals."""
    d = out / f"{a.task}-seed{seed}-curve"
    d.mkdir(parents=True, exist_ok=True)
    curve_path = d / "curve.json"
    curve = json.loads(curve_path.read_text()) if curve_path.exists() else {"points": []}
    env = VecMonitor(TriFingerSB3VecEnv(a.task, num_envs=1, workers=1))
    if (d / "model.zip").exists():
        model = SAC.load(d / "model.zip", env=env)
        model.load_replay_buffer(d / "buffer.pkl")
        print(f"{d}: resumed at {model.num_timesteps} steps", flush=True)
    else:
        model = new_sac(env, seed)
    cpu = curve.get("train_cpu_s", 0.0)
    while model.num_timesteps < a.steps:
        c0 = time.process_time()
        model.learn(min(a.eval_every, a.steps - model.num_timesteps), reset_num_timesteps=False)
        cpu += time.process_time() - c0
        rate = evaluate(model, a.task, a.curve_goals, 100)
        curve["points"].append({"steps": model.num_timesteps, "minutes_of_data": model.num_timesteps * 0.1 / 60,
                                "success_rate": rate, "goals": a.curve_goals})
        curve["train_cpu_s"] = cpu
        model.save(d / "model.zip")
        model.save_replay_buffer(d / "buffer.pkl")
        tmp = curve_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(curve, indent=2))
        os.replace(tmp, curve_path)
        print(f"{a.task} seed {seed}: {model.num_timesteps} steps ({model.num_timesteps / 600:.0f} min of data), "
              f"success {100 * rate:.1f}% on {a.curve_goals} goals, {cpu:.0f} s CPU", flush=True)
    if "final" not in curve:
        curve["final"] = {"steps": model.num_timesteps, "success_rate": evaluate(model, a.task, a.goals, 100), "goals": a.goals}
        curve["command"] = (f"experiments/model-free/sac_her.py --task {a.task} --seeds {seed} --steps {a.steps} "
                            f"--eval-every {a.eval_every} --curve-goals {a.curve_goals} --goals {a.goals}")
        tmp = curve_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(curve, indent=2))
        os.replace(tmp, curve_path)
    print(f"{a.task} seed {seed}: final {100 * curve['final']['success_rate']:.1f}% on {a.goals} goals", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="cube")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--steps", type=int, default=18_000)
    ap.add_argument("--goals", type=int, default=1000)
    ap.add_argument("--out", default="runs/sac-her")
    ap.add_argument("--eval-every", type=int, default=0,
                    help="evaluate, and save a resumable checkpoint, every N steps (a curve)")
    ap.add_argument("--curve-goals", type=int, default=200)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    for seed in a.seeds:
        if a.eval_every > 0:
            checkpointed(a, seed, out)
            continue
        path = out / f"{a.task}-seed{seed}-{a.steps}.json"
        if path.exists():
            print(f"{path}: done, skipped")
            continue
        env = VecMonitor(TriFingerSB3VecEnv(a.task, num_envs=1, workers=1))
        model = new_sac(env, seed)
        t0, c0 = time.time(), time.process_time()
        model.learn(a.steps)
        wall, cpu = time.time() - t0, time.process_time() - c0
        rate = evaluate(model, a.task, a.goals, 100)
        rec = {
            "task": a.task,
            "seed": seed,
            "steps": a.steps,
            "minutes_of_data": a.steps * 0.1 / 60,
            "success_rate": rate,
            "goals": a.goals,
            "train_wall_s": wall,
            "train_cpu_s": cpu,
            "train_success_last_100_episodes": float(np.mean(model.ep_success_buffer)) if model.ep_success_buffer else None,
            "command": f"experiments/model-free/sac_her.py --task {a.task} --seeds {seed} --steps {a.steps} --goals {a.goals}",
        }
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(rec, indent=2))
        os.replace(tmp, path)
        print(f"{a.task} seed {seed}: {a.steps} steps in {wall:.0f} s, success {100 * rate:.1f}% on {a.goals} goals")


if __name__ == "__main__":
    main()
