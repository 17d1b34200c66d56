"""PPO from Stable-Baselines3 on the TriFinger cube, through the Rust vector environment.

    pip install 'lcsrl[sb3]'
    python examples/python/sb3_ppo.py [--steps 18000] [--envs 4] [--seed 1]

The actions are normalised (``Box(-1, 1, float32)``), so SB3's initial σ of 1 spans the
robot's bound rather than clipping. At the end: the deterministic policy's success on 100
seeded goals (episode seeds 100…199).
"""

from __future__ import annotations

import argparse

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

from lcsrl.sb3 import TriFingerSB3VecEnv

from sb3_sac_her import success_rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="cube")
    ap.add_argument("--steps", type=int, default=18_000)
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--goals", type=int, default=100)
    a = ap.parse_args()
    env = VecMonitor(TriFingerSB3VecEnv(a.task, num_envs=a.envs))
    model = PPO("MultiInputPolicy", env, n_steps=500, batch_size=100, seed=a.seed, verbose=1)
    model.learn(a.steps)
    print(f"PPO, {a.steps} steps: success {100 * success_rate(model, a.task, a.goals, 100):.1f}% on {a.goals} goals")


if __name__ == "__main__":
    main()
