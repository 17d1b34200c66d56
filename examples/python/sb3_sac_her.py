"""SAC + HER from Stable-Baselines3 on the TriFinger cube, through the Rust vector environment.

    pip install 'lcsrl[sb3]'          # Stable-Baselines3 and its torch (several GB)
    python examples/python/sb3_sac_her.py [--steps 18000] [--envs 4] [--sparse] [--seed 1]

18 000 environment steps are LCS-RL's 30 minutes of data (0.1 s per step). The dense reward
(the paper's eq. 14) is relabelled exactly from each step's info, which HER passes only with
``copy_info_dict=True``; ``--sparse`` trains on gymnasium-robotics' −1/0 reward instead. At the
end: the success rate of the deterministic policy on 100 seeded goals (episode seeds 100…199,
as ``lcsrl eval --seed 100`` draws them).
"""

from __future__ import annotations

import argparse

import numpy as np
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.vec_env import VecMonitor

from lcsrl.sb3 import TriFingerSB3VecEnv


def success_rate(model, task: str, goals: int, seed: int) -> float:
    env = TriFingerSB3VecEnv(task, num_envs=1, workers=1)
    wins = 0
    for k in range(goals):
        env.seed(seed + k)
        obs = env.reset()
        done = np.array([False])
        while not done[0]:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, done, infos = env.step(action)
        wins += int(infos[0]["success"])
    return wins / goals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="cube")
    ap.add_argument("--steps", type=int, default=18_000)
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sparse", action="store_true")
    ap.add_argument("--goals", type=int, default=100)
    a = ap.parse_args()
    reward = "sparse" if a.sparse else "dense"
    env = VecMonitor(TriFingerSB3VecEnv(a.task, num_envs=a.envs, reward_type=reward))
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"copy_info_dict": not a.sparse},
        learning_starts=min(1000, a.steps // 2),
        seed=a.seed,
        verbose=1,
    )
    model.learn(a.steps)
    print(f"SAC + HER ({reward}), {a.steps} steps: success {100 * success_rate(model, a.task, a.goals, 100):.1f}% "
          f"on {a.goals} goals")


if __name__ == "__main__":
    main()
