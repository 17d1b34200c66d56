"""Stable-Baselines3's vector environment over the Rust one: ``pip install lcsrl[sb3]``.

:class:`TriFingerSB3VecEnv` is an SB3 ``VecEnv`` whose N TriFinger environments step in
parallel in Rust (the GIL released), with SB3's conventions: same-step autoreset (the
observation after an episode's last step is the next episode's first; the last one is
``infos[i]["terminal_observation"]``), ``infos[i]["TimeLimit.truncated"]`` at the end of an
episode (the episodes end by their time limit), ``infos[i]["is_success"]`` (SB3's success
rate), and ``compute_reward`` reachable through ``env_method`` as ``HerReplayBuffer`` calls it::

    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.vec_env import VecMonitor
    from lcsrl.sb3 import TriFingerSB3VecEnv

    env = VecMonitor(TriFingerSB3VecEnv("cube", num_envs=4))
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"copy_info_dict": True})   # the dense reward needs infos
    model.learn(18_000)

With ``reward_type="sparse"`` the reward needs no info (``copy_info_dict`` may stay False).
Actions are normalised, ``Box(-1, 1, (6,), float32)`` (``actions="metric"``: metres).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError(
        "lcsrl.sb3 needs Stable-Baselines3: pip install 'lcsrl[sb3]' (or pip install "
        "stable-baselines3)"
    ) from e

from ._lcsrl import RawVecEnv, Task
from .envs import _GoalReward, _action_space, _observation_space, _scaled, _task

__all__ = ["TriFingerSB3VecEnv"]

_MAX_SEED = 2**63


class TriFingerSB3VecEnv(_GoalReward, VecEnv):
    """``num_envs`` TriFinger environments of ``task`` as one SB3 ``VecEnv`` (see the module
    doc). ``seed(s)`` (or SB3's ``seed=``) seeds environment i with ``s + i`` at the next
    reset; an episode that ends is followed by the seed + ``num_envs``. ``workers``: the Rust
    threads (default: the cores, at most ``num_envs``)."""

    def __init__(
        self,
        task: Task | str = "cube",
        num_envs: int = 4,
        workers: int | None = None,
        actions: str = "normalized",
        reward_type: str = "dense",
    ):
        self.task = _task(task)
        self._raw = RawVecEnv(self.task, num_envs, workers=workers, autoreset="same-step")
        self.actions = actions
        self._scale = float(self.task.action_bound) if actions == "normalized" else 1.0
        self.render_mode = None
        super().__init__(num_envs, _observation_space(), _action_space(self.task, actions))
        self._init_reward(reward_type)
        self._goals = np.zeros((num_envs, 3))
        self._actions: np.ndarray | None = None
        self._rng = np.random.default_rng()

    def _obs(self, x: np.ndarray) -> dict[str, np.ndarray]:
        return {"observation": x, "achieved_goal": x[:, :3].copy(), "desired_goal": self._goals.copy()}

    def reset(self) -> dict[str, np.ndarray]:
        if all(s is not None for s in self._seeds):
            seeds = [int(s) for s in self._seeds]
        else:
            seeds = [int(s) for s in self._rng.integers(0, _MAX_SEED, size=self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        x = self._raw.reset(seeds)
        self._goals = self._raw.goals()
        self.reset_infos = [{"seed": s, "goal": g.copy()} for s, g in zip(seeds, self._goals)]
        return self._obs(x)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait without step_async")
        actions = self._actions
        if self._scale != 1.0:
            actions = _scaled(actions, self._scale, "actions")
        self._actions = None
        x, rewards, dones, info = self._raw.step(actions)
        goals_before = self._goals
        if self.reward_type == "sparse":
            ended = np.where(dones[:, None], info["final_obs"][:, :3], x[:, :3])
            rewards = self._sparse(ended, goals_before)
        self._goals = info["goal"]
        obs = self._obs(x)
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            d = {
                "success": bool(info["success"][i]),
                "is_success": np.float32(info["success"][i]),
                "pos_err": float(info["pos_err"][i]),
                "yaw_err": float(info["yaw_err"][i]),
                "cost": float(info["cost"][i]),
                "cost_goal_free": float(info["cost_goal_free"][i]),
                "cost_tip_obj": float(info["cost_tip_obj"][i]),
                "cost_u": float(info["cost_u"][i]),
                "prev_achieved_goal": info["prev_achieved_goal"][i].copy(),
                "is_last": bool(dones[i]),
                "TimeLimit.truncated": bool(dones[i]),
            }
            if dones[i]:
                xf = info["final_obs"][i]
                d["terminal_observation"] = {
                    "observation": xf.copy(),
                    "achieved_goal": xf[:3].copy(),
                    "desired_goal": info["final_goal"][i].copy(),
                }
            infos.append(d)
        return obs, np.asarray(rewards, dtype=np.float32), dones.copy(), infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: Any = None, **method_kwargs) -> list[Any]:
        f = getattr(self, method_name)
        return [f(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]

    @property
    def workers(self) -> int:
        return self._raw.workers
