"""The TriFinger tasks as Gymnasium environments, in the goal-conditioned form.

Observation (a dict, float64):

- ``observation``: the state x (9,): object xy (m), object yaw (rad, unwrapped), the three
  fingertips' xy (m) (paper eq. 9);
- ``achieved_goal``: the object's pose (x, y, yaw), ``observation[:3]``;
- ``desired_goal``: the goal pose (x, y, yaw).

Action: Δp of the three fingertips in xy (6,) (paper eq. 10). By default normalised,
``Box(-1, 1, (6,), float32)`` as FetchPush's: the metric action is ``a × task.action_bound``
metres per step. ``actions="metric"`` gives the paper's space instead, metres in
±``task.action_bound`` (float64): what :class:`lcsrl.Mpc` and :class:`lcsrl.ScriptedPolicy`
return, and what ``lcsrl rollout`` applies. Reward: −C(x_t, u_t) (eq. 13), minus ``task.fail_penalty`` at the last step
if the goal is not reached (eq. 14). An episode has ``task.episode_len`` steps and ends by
``truncated=True`` (a time limit); ``terminated`` is always False (success is judged at the
last step, eq. 12). :meth:`TriFingerEnv.compute_reward` gives the same reward for any goal
from ``achieved_goal``, ``desired_goal`` and ``info``, so goal relabelling (HER) is exact.
``reward_type="sparse"`` (gymnasium-robotics' convention) gives instead −1 at every step whose
object pose is not within the task's success tolerance of the goal and 0 where it is; its
``compute_reward`` needs no info.

Same seed, same numbers: ``reset(seed=s)`` is ``lcsrl rollout --seed s`` (the reset noise
and, unless ``options={"goal": (x, y, yaw)}``, the goal drawn from ``s``).
"""

from __future__ import annotations

import os
import re
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._lcsrl import NU, NX, RawEnv, RawVecEnv, Task

__all__ = ["ENV_IDS", "TriFingerEnv", "TriFingerVectorEnv", "env_id", "register_envs"]

_MAX_SEED = 2**63
# Gymnasium >= 1.1 names its autoreset modes; 1.0 has only next-step autoreset.
_NEXT_STEP = getattr(getattr(gym.vector, "AutoresetMode", None), "NEXT_STEP", "next_step")


def env_id(task_name: str) -> str:
    """The Gymnasium id of a built-in task: ``cube`` → ``lcsrl/TriFingerCube-v0``,
    ``sugar-box`` → ``lcsrl/TriFingerSugarBox-v0``."""
    camel = "".join(p[:1].upper() + p[1:] for p in re.split(r"[-_ ]+", task_name) if p)
    return f"lcsrl/TriFinger{camel}-v0"


#: Gymnasium id → built-in task name.
ENV_IDS: dict[str, str] = {env_id(n): n for n in Task.builtin_names()}


def _task(task: Task | str) -> Task:
    return task if isinstance(task, Task) else Task(task)


def _observation_space() -> spaces.Dict:
    box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731
    return spaces.Dict(
        {"observation": box(NX), "achieved_goal": box(3), "desired_goal": box(3)}
    )


_ACTIONS = ("normalized", "metric")


def _action_space(task: Task, actions: str) -> spaces.Box:
    """The action space of ``actions`` ("normalized" or "metric") for ``task``."""
    if actions not in _ACTIONS:
        raise ValueError(f"actions = {actions!r}: expected 'normalized' or 'metric'")
    if actions == "metric":
        b = float(task.action_bound)
        return spaces.Box(-b, b, (NU,), np.float64)
    return spaces.Box(-1.0, 1.0, (NU,), np.float32)


def _scaled(action: Any, scale: float, what: str) -> Any:
    """A normalised action in metres (``action × scale``); the Rust side checks its shape."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: expected an array of numbers ({e})") from None
    return a * scale


def _stacked(info: Any, key: str) -> np.ndarray:
    """``info[key]`` of an info dict, or stacked over a sequence of them."""
    if isinstance(info, dict):
        return np.asarray(info[key], dtype=np.float64)
    return np.array([i[key] for i in info], np.float64)


class _GoalReward:
    """compute_reward shared by the single and the vector environment."""

    task: Task

    def _init_reward(self, reward_type: str = "dense") -> None:
        if reward_type not in ("dense", "sparse"):
            raise ValueError(
                f"reward_type = {reward_type!r}: 'dense' (the paper's eq. 14) or 'sparse' "
                "(−1 until the goal is reached, 0 there)"
            )
        self.reward_type = reward_type
        w = self.task.cost_weights()
        self._w_pos = float(w["obj_pos"])
        self._w_yaw = float(w["obj_yaw"])
        self._success_pos = float(self.task.success_pos)
        self._success_yaw = float(self.task.success_yaw)
        self._fail_penalty = float(self.task.fail_penalty)

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray | float:
        """The reward of a step for any desired goal (goal relabelling).

        ``achieved_goal``: the object's pose after the step (the observation's
        ``achieved_goal``); ``desired_goal``: the goal to score against; ``info``: the step's
        info dict (or a sequence of them, or a dict of stacked arrays), which holds
        ``prev_achieved_goal`` (the pose before the step, on which the cost is evaluated),
        ``cost_tip_obj`` and ``cost_u`` (the cost's goal-free terms; ``cost_goal_free`` is
        their sum) and ``is_last``. With the step's own goal this is the step's reward, equal
        to the last bit (the same terms summed in the same order). Shapes (3,) or (B, 3) →
        float or (B,). Stable-Baselines3's ``HerReplayBuffer`` passes the stored infos only
        with ``replay_buffer_kwargs={"copy_info_dict": True}``. With ``reward_type="sparse"``:
        −1 where ``achieved_goal`` is not within the success tolerance of ``desired_goal``, 0
        where it is (``info`` unused; it may be None or empty).
        """
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        if self.reward_type == "sparse":
            return self._sparse(ag, dg)
        if isinstance(info, dict):
            info_keys = info
            prev = np.asarray(info["prev_achieved_goal"], dtype=np.float64)
            last = np.asarray(info["is_last"], dtype=bool)
        else:
            info = list(info)
            info_keys = info[0] if info else {}
            if info and "prev_achieved_goal" not in info_keys:
                raise ValueError(
                    "compute_reward: the dense reward (eq. 14) needs each step's info "
                    "(prev_achieved_goal, cost_tip_obj, cost_u, is_last); with "
                    "Stable-Baselines3's HerReplayBuffer pass replay_buffer_kwargs="
                    "{'copy_info_dict': True}, or use reward_type='sparse'"
                )
            prev = np.stack([np.asarray(i["prev_achieved_goal"], np.float64) for i in info])
            last = np.array([i["is_last"] for i in info], bool)
        if "cost_tip_obj" in info_keys:
            # eq. 13's terms in the order the step sums them: equal to its reward to the bit.
            tip = _stacked(info, "cost_tip_obj")
            cu = _stacked(info, "cost_u")
        else:
            tip = _stacked(info, "cost_goal_free")
            cu = 0.0
        if ag.shape[-1:] != (3,) or dg.shape[-1:] != (3,) or prev.shape[-1:] != (3,):
            raise ValueError(
                f"compute_reward: goals must have 3 entries (x, y, yaw) in the last axis; "
                f"got achieved_goal {ag.shape}, desired_goal {dg.shape}, "
                f"prev_achieved_goal {prev.shape}"
            )
        d_prev = prev - dg
        cost = (
            tip
            + self._w_pos * (d_prev[..., 0] * d_prev[..., 0] + d_prev[..., 1] * d_prev[..., 1])
            + self._w_yaw * (d_prev[..., 2] * d_prev[..., 2])
        ) + cu
        d = ag - dg
        pos_err = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        yaw_err = np.sqrt(d[..., 2] ** 2)
        success = (pos_err <= self._success_pos) & (yaw_err <= self._success_yaw)
        reward = -cost - self._fail_penalty * (last & ~success)
        return float(reward) if np.ndim(reward) == 0 else reward


    def _success(self, ag: np.ndarray, dg: np.ndarray) -> np.ndarray:
        if ag.shape[-1:] != (3,) or dg.shape[-1:] != (3,):
            raise ValueError(
                f"compute_reward: goals must have 3 entries (x, y, yaw) in the last axis; "
                f"got achieved_goal {ag.shape}, desired_goal {dg.shape}"
            )
        d = ag - dg
        pos_err = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        yaw_err = np.sqrt(d[..., 2] ** 2)
        return (pos_err <= self._success_pos) & (yaw_err <= self._success_yaw)

    def _sparse(self, ag: np.ndarray, dg: np.ndarray) -> np.ndarray | float:
        reward = -(~self._success(ag, dg)).astype(np.float64)
        return float(reward) if np.ndim(reward) == 0 else reward


class TriFingerEnv(_GoalReward, gym.Env):
    """One TriFinger task as a goal-conditioned Gymnasium environment (see the module doc).

    ``task``: a :class:`lcsrl.Task`, a built-in name (``lcsrl task list``) or a task TOML
    file. ``render_mode="rgb_array"``: :meth:`render` returns the top-down picture of
    ``lcsrl rollout``'s GIF (480, 480, 3) uint8, with the object's path since the reset.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        task: Task | str = "cube",
        render_mode: str | None = None,
        actions: str = "normalized",
        reward_type: str = "dense",
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not supported (supported: 'rgb_array', None)"
            )
        self.task = _task(task)
        self.render_mode = render_mode
        self._raw = RawEnv(self.task, record_frames=render_mode == "rgb_array")
        self.action_space = _action_space(self.task, actions)
        self.actions = actions
        # The metric action is the normalised one times the bound (eq. 10's Δp in metres).
        self._scale = float(self.task.action_bound) if actions == "normalized" else 1.0
        self.observation_space = _observation_space()
        self.metadata = dict(self.metadata, render_fps=1.0 / self.task.control_dt)
        self._init_reward(reward_type)
        self._goal = np.zeros(3)
        self._last_seed: int | None = None
        self._episode: dict[str, Any] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """pickle and copy: the task, the settings and the episode so far (seed, goal,
        actions), from which :meth:`__setstate__` replays the same state."""
        return {
            "task": self.task,
            "render_mode": self.render_mode,
            "actions": self.actions,
            "reward_type": self.reward_type,
            "episode": self._episode,
            "np_random": None if self._np_random is None else self._np_random.bit_generator.state,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(
            state["task"], state["render_mode"], state["actions"], state.get("reward_type", "dense")
        )
        if state["np_random"] is not None:
            self.np_random = np.random.Generator(np.random.PCG64())
            self.np_random.bit_generator.state = state["np_random"]
        ep = state["episode"]
        if ep is not None:
            self._raw.reset(ep["seed"], ep["goal"])
            for a in ep["actions"]:
                self._raw.step_tuple(a)
            self._goal = self._raw.goal
            self._last_seed = ep["seed"]
            self._episode = {"seed": ep["seed"], "goal": ep["goal"], "actions": list(ep["actions"])}

    @property
    def raw(self) -> RawEnv:
        """The Rust environment (state, goal, fingertips, object pose)."""
        return self._raw

    def _obs(self, x: np.ndarray) -> dict[str, np.ndarray]:
        return {"observation": x, "achieved_goal": x[:3].copy(), "desired_goal": self._goal.copy()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts an episode. ``seed`` (a non-negative int) is the Rust environment's seed, as
        ``lcsrl rollout --seed``; without one, a seed is drawn from ``self.np_random``.
        ``options={"goal": (x, y, yaw)}`` sets the goal (else drawn from the seed). The info
        holds the ``seed`` used and the ``goal``."""
        if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        super().reset(seed=None if seed is None else int(seed))
        s = int(self.np_random.integers(0, _MAX_SEED)) if seed is None else int(seed)
        goal = None
        if options:
            unknown = set(options) - {"goal"}
            if unknown:
                raise ValueError(f"reset: unknown options {sorted(unknown)} (known: 'goal')")
            goal = options.get("goal")
        x = self._raw.reset(s, goal)
        self._goal = self._raw.goal
        self._last_seed = s
        # The episode so far, from which a pickled copy rebuilds its state (MuJoCo's data is
        # not copied: the same seed and actions give the same state, bit for bit).
        self._episode = {"seed": s, "goal": self._goal.copy(), "actions": []}
        return self._obs(x), {"seed": s, "goal": self._goal.copy()}

    def step(self, action: Any):
        """One control step: ``(obs, reward, terminated, truncated, info)``; ``info`` has
        ``success``, ``pos_err``, ``yaw_err``, ``cost``, ``cost_goal_free``,
        ``prev_achieved_goal`` and ``is_last``."""
        if self._scale != 1.0:
            action = _scaled(action, self._scale, "action")
        x, r, done, success, pos_err, yaw_err, cost, free, prev, terms = self._raw.step_tuple(action)
        if self._episode is not None:
            self._episode["actions"].append(np.array(action, dtype=np.float64))
        info = {
            "success": success,
            "is_success": np.float32(success),
            "pos_err": pos_err,
            "yaw_err": yaw_err,
            "cost": cost,
            "cost_goal_free": free,
            "cost_tip_obj": terms[0],
            "cost_u": terms[1],
            "prev_achieved_goal": prev,
            "is_last": done,
        }
        if self.reward_type == "sparse":
            r = self._sparse(x[:3], self._goal)
        return self._obs(x), r, False, done, info

    def render(self):
        """The current frame (480, 480, 3) uint8 with ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        return self._raw.render()

    def save_frame(self, path: str | os.PathLike) -> None:
        """Writes the current frame (the picture of :meth:`render`) to a PNG file."""
        self._raw.save_png(os.fspath(path))


def _seeds(seed: int | Sequence[int] | None, n: int, rng: np.random.Generator) -> list[int]:
    if seed is None:
        return [int(s) for s in rng.integers(0, _MAX_SEED, size=n)]
    if isinstance(seed, (int, np.integer)):
        if seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        return [int(seed) + i for i in range(n)]
    seeds = [int(s) for s in seed]
    if len(seeds) != n or any(s < 0 for s in seeds):
        raise ValueError(f"seed: expected {n} non-negative integers, got {seed!r}")
    return seeds


class TriFingerVectorEnv(_GoalReward, gym.vector.VectorEnv):
    """``num_envs`` TriFinger environments stepped in parallel in Rust on ``workers`` threads
    (default: the cores, at most ``num_envs``), the GIL released while they step.

    Gymnasium's next-step autoreset: the step after an environment's last one resets it
    (seed: its previous episode's seed + ``num_envs``) and returns its x₀ with reward 0 and
    ``info["reset"]`` true (such a step is no transition: leave it out of relabelling).
    ``reset(seed=s)`` seeds environment i with ``s + i`` (a list gives each its own);
    ``options={"goal": (N, 3) array}`` sets the goals. ``info`` holds arrays (N,) or (N, 3):
    ``success``, ``pos_err``, ``yaw_err``, ``cost``, ``cost_goal_free``,
    ``prev_achieved_goal``, ``goal``, ``reset``, ``is_last``.
    """

    metadata = {"render_modes": [], "autoreset_mode": _NEXT_STEP}

    def __init__(
        self,
        task: Task | str = "cube",
        num_envs: int = 2,
        workers: int | None = None,
        max_episode_steps: int | None = None,
        actions: str = "normalized",
        reward_type: str = "dense",
    ):
        self.task = _task(task)
        # gym.make_vec passes the registry's max_episode_steps; the episodes end by themselves.
        if max_episode_steps is not None and max_episode_steps != self.task.episode_len:
            raise ValueError(
                f"max_episode_steps = {max_episode_steps}: the task's episodes are "
                f"{self.task.episode_len} steps (episode_len); change it in a task file"
            )
        self._raw = RawVecEnv(self.task, num_envs, workers=workers)
        self.num_envs = num_envs
        self.render_mode = None
        self.single_action_space = _action_space(self.task, actions)
        self.actions = actions
        self._scale = float(self.task.action_bound) if actions == "normalized" else 1.0
        self.single_observation_space = _observation_space()
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self._init_reward(reward_type)
        self._goals = np.zeros((num_envs, 3))
        self._episode: dict[str, Any] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """pickle and copy: the task, the settings and every step since the reset, from which
        :meth:`__setstate__` replays the same state (autoresets included)."""
        return {
            "task": self.task,
            "num_envs": self.num_envs,
            "workers": self.workers,
            "actions": self.actions,
            "reward_type": self.reward_type,
            "episode": self._episode,
            "np_random": None if self._np_random is None else self._np_random.bit_generator.state,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(
            state["task"],
            state["num_envs"],
            state["workers"],
            actions=state["actions"],
            reward_type=state.get("reward_type", "dense"),
        )
        if state["np_random"] is not None:
            self.np_random = np.random.Generator(np.random.PCG64())
            self.np_random.bit_generator.state = state["np_random"]
        ep = state["episode"]
        if ep is not None:
            self._raw.reset(ep["seeds"], ep["goals"])
            info = {"goal": self._raw.goals()}
            for a in ep["actions"]:
                _, _, _, info = self._raw.step(a)
            self._goals = info["goal"]
            self._episode = {"seeds": ep["seeds"], "goals": ep["goals"], "actions": list(ep["actions"])}

    @property
    def workers(self) -> int:
        return self._raw.workers

    def _obs(self, x: np.ndarray) -> dict[str, np.ndarray]:
        return {"observation": x, "achieved_goal": x[:, :3].copy(), "desired_goal": self._goals.copy()}

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            super().reset(seed=None)
        else:
            super().reset(seed=seed)
        seeds = _seeds(seed, self.num_envs, self.np_random)
        goals = None
        if options:
            unknown = set(options) - {"goal"}
            if unknown:
                raise ValueError(f"reset: unknown options {sorted(unknown)} (known: 'goal')")
            goals = options.get("goal")
        x = self._raw.reset(seeds, goals)
        self._goals = self._raw.goals()
        self._episode = {"seeds": list(seeds), "goals": self._goals.copy(), "actions": []}
        return self._obs(x), {"seed": np.array(seeds, dtype=np.uint64), "goal": self._goals.copy()}

    def step(self, actions: Any):
        if self._scale != 1.0:
            actions = _scaled(actions, self._scale, "actions")
        x, rewards, dones, info = self._raw.step(actions)
        if self._episode is not None:
            self._episode["actions"].append(np.array(actions, dtype=np.float64))
        if self.reward_type == "sparse":
            # The step's pose against the goal it was taken for; 0 on an autoreset step.
            rewards = np.where(info["reset"], 0.0, self._sparse(x[:, :3], self._goals))
        self._goals = info["goal"]
        info["is_last"] = dones
        info["is_success"] = info["success"].astype(np.float32)
        terminated = np.zeros(self.num_envs, dtype=bool)
        return self._obs(x), rewards, terminated, dones, info

    def close_extras(self, **kwargs: Any) -> None:
        pass


def register_envs() -> None:
    """Registers ``lcsrl/TriFinger<Task>-v0`` for every built-in task and
    ``lcsrl/TriFinger-v0`` (``gym.make("lcsrl/TriFinger-v0", task="my-task.toml")``)."""
    for eid, name in ENV_IDS.items():
        if eid not in gym.registry:
            gym.register(
                id=eid,
                entry_point="lcsrl.envs:TriFingerEnv",
                vector_entry_point="lcsrl.envs:TriFingerVectorEnv",
                kwargs={"task": name},
                max_episode_steps=int(Task(name).episode_len),
            )
    if "lcsrl/TriFinger-v0" not in gym.registry:
        gym.register(
            id="lcsrl/TriFinger-v0",
            entry_point="lcsrl.envs:TriFingerEnv",
            vector_entry_point="lcsrl.envs:TriFingerVectorEnv",
            kwargs={"task": "cube"},
        )
