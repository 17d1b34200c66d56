"""The Gymnasium environments: Gymnasium's checker on every built-in task, the CLI's
trajectories from the same seed, exact goal relabelling, the vector environment."""

from __future__ import annotations

import json
import subprocess
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lcsrl

BUILTIN = lcsrl.Task.builtin_names()


def test_every_builtin_task_is_registered():
    assert set(lcsrl.ENV_IDS.values()) == set(BUILTIN)
    assert lcsrl.env_id("cube") == "lcsrl/TriFingerCube-v0"
    assert lcsrl.env_id("sugar-box") == "lcsrl/TriFingerSugarBox-v0"
    for eid in lcsrl.ENV_IDS:
        assert eid in gym.registry


@pytest.mark.parametrize("task", BUILTIN)
def test_gymnasium_env_checker_passes(task):
    env = gym.make(lcsrl.env_id(task), render_mode="rgb_array")
    with warnings.catch_warnings():
        # The action space is in metres per step (±action_bound), not normalised to [-1, 1]:
        # the checker only recommends that.
        warnings.filterwarnings("ignore", message=".*symmetric and normalized.*")
        warnings.filterwarnings("ignore", message=".*recommend.*")
        # The state is unbounded (the object may leave the arena; the yaw is unwrapped).
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_task_file_and_generic_id(tmp_path):
    path = tmp_path / "heavy-cube.toml"
    text = lcsrl.Task("cube").to_toml().replace('name = "cube"', 'name = "heavy-cube"')
    path.write_text(text)
    env = gym.make("lcsrl/TriFinger-v0", task=str(path))
    obs, info = env.reset(seed=1)
    assert env.unwrapped.task.name == "heavy-cube"
    assert obs["observation"].shape == (9,)


def _cli_rollout(lcsrl_bin, tmp_path, *args):
    out = tmp_path / "rollout"
    subprocess.run([str(lcsrl_bin), "rollout", "--out", str(out), *args], check=True,
                   capture_output=True)
    return json.loads((out / "trajectory.json").read_text())


@pytest.mark.parametrize(
    "policy,seed,goal,task",
    [("random", 7, None, "cube"), ("push", 3, "0.04,-0.03,0.2", "cube"), ("push", 11, None, "mug")],
)
def test_same_seed_same_trajectory_as_the_cli(lcsrl_bin, tmp_path, policy, seed, goal, task):
    args = ["--task", task, "--policy", policy, "--seed", str(seed)]
    if goal:
        args += ["--goal", goal]
    traj = _cli_rollout(lcsrl_bin, tmp_path, *args)
    env = gym.make(lcsrl.env_id(task), actions="metric")  # the CLI applies metres
    options = {"goal": [float(v) for v in goal.split(",")]} if goal else None
    obs, info = env.reset(seed=seed, options=options)
    np.testing.assert_array_equal(info["goal"], traj["goal"])
    scripted = lcsrl.ScriptedPolicy(task, policy, seed)
    states, actions, rewards = [obs["observation"]], [], []
    truncated = False
    while not truncated:
        u = scripted.act(obs["observation"], obs["desired_goal"])
        obs, r, terminated, truncated, info = env.step(u)
        assert not terminated
        states.append(obs["observation"])
        actions.append(u)
        rewards.append(r)
    # Bit for bit: the same library code from the same seed.
    np.testing.assert_array_equal(np.array(actions), np.array(traj["actions"]))
    np.testing.assert_array_equal(np.array(states), np.array(traj["states"]))
    np.testing.assert_array_equal(np.array(rewards), np.array(traj["rewards"]))
    assert info["success"] == traj["success"]
    assert info["pos_err"] == traj["final_pos_err"]


def _episode(env, seed, actions, goal=None):
    obs, _ = env.reset(seed=seed, options=None if goal is None else {"goal": goal})
    out = []
    for u in actions:
        nxt, r, _, trunc, info = env.step(u)
        out.append((nxt, r, info))
        if trunc:
            break
    return out


def test_compute_reward_relabels_exactly():
    env = lcsrl.TriFingerEnv("cube", actions="metric")
    rng = np.random.default_rng(0)
    b = env.task.action_bound
    actions = rng.uniform(-b, b, size=(env.task.episode_len, 6))
    steps = _episode(env, 5, actions)
    # The step's own goal gives the step's reward.
    for obs, r, info in steps:
        assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == r  # to the bit
    # Batched, with info as a list of dicts.
    ag = np.stack([o["achieved_goal"] for o, _, _ in steps])
    dg = np.stack([o["desired_goal"] for o, _, _ in steps])
    infos = [i for _, _, i in steps]
    np.testing.assert_array_equal(env.compute_reward(ag, dg, infos), [r for _, r, _ in steps])
    # Another goal: the reward the same episode (same seed, same actions) gets when that goal is
    # set at the reset (the trajectory does not depend on the goal).
    other = np.array([0.03, -0.02, 0.4])
    relabelled = _episode(env, 5, actions, goal=other)
    for (o1, _, i1), (o2, r2, _) in zip(steps, relabelled):
        np.testing.assert_array_equal(o1["observation"], o2["observation"])
        assert env.compute_reward(o1["achieved_goal"], other, i1) == r2
    # The last step's goal where the object ended: success, no fail penalty.
    last_obs, _, last_info = steps[-1]
    reached = last_obs["achieved_goal"]
    assert last_info["is_last"]
    with_goal = env.compute_reward(reached, reached, last_info)
    assert with_goal > -env.task.fail_penalty / 2


def test_render_returns_rgb_frames(tmp_path):
    env = gym.make("lcsrl/TriFingerCube-v0", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(6))
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    assert frame.std() > 0  # not blank
    assert lcsrl.TriFingerEnv("cube").render() is None
    env.unwrapped.save_frame(tmp_path / "frame.png")
    assert (tmp_path / "frame.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_vector_env_matches_single_envs_and_autoresets():
    n = 3
    venv = lcsrl.TriFingerVectorEnv("cube", num_envs=n, workers=2, actions="metric")
    single = lcsrl.TriFingerEnv("cube", actions="metric")
    obs, info = venv.reset(seed=40)
    rng = np.random.default_rng(1)
    b = venv.task.action_bound
    length = venv.task.episode_len
    acts = rng.uniform(-b, b, size=(length + 1, n, 6))
    trajs = [venv.step(a) for a in acts]
    for i in range(n):
        o, _ = single.reset(seed=40 + i)
        np.testing.assert_array_equal(o["observation"], obs["observation"][i])
        for k in range(length):
            o, r, term, trunc, inf = single.step(acts[k, i])
            vo, vr, vterm, vtrunc, vinf = trajs[k]
            np.testing.assert_array_equal(o["observation"], vo["observation"][i])
            assert r == vr[i] and trunc == vtrunc[i] and not vterm[i]
            assert inf["cost_goal_free"] == vinf["cost_goal_free"][i]
        # Next-step autoreset: seed 40 + i + n, reward 0.
        vo, vr, _, vtrunc, vinf = trajs[length]
        assert vinf["reset"][i] and vr[i] == 0.0 and not vtrunc[i]
        o, _ = single.reset(seed=40 + i + n)
        np.testing.assert_array_equal(o["observation"], vo["observation"][i])
    # One worker gives the same numbers as two.
    seq = lcsrl.TriFingerVectorEnv("cube", num_envs=n, workers=1, actions="metric")
    o1, _ = seq.reset(seed=40)
    for k in range(5):
        a, _, _, _, _ = seq.step(acts[k])
        np.testing.assert_array_equal(a["observation"], trajs[k][0]["observation"])
    # compute_reward on the vector env's batched info.
    vo, vr, _, _, vinf = trajs[3]
    np.testing.assert_allclose(venv.compute_reward(vo["achieved_goal"], vo["desired_goal"], vinf), vr, rtol=1e-12)


def test_gym_make_vec_uses_the_rust_vector_env():
    venv = gym.make_vec("lcsrl/TriFingerCube-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, lcsrl.TriFingerVectorEnv)
    obs, _ = venv.reset(seed=0)
    assert obs["observation"].shape == (2, 9)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown task 'pyramid'"):
        lcsrl.TriFingerEnv("pyramid")
    with pytest.raises(ValueError, match="unknown task 'pyramid'"):
        gym.make("lcsrl/TriFinger-v0", task="pyramid")
    with pytest.raises(OSError, match="no/such/task.toml"):
        lcsrl.Task("no/such/task.toml")
    env = lcsrl.TriFingerEnv("cube")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action: expected shape \(6,\), got \(5,\)"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match=r"action: expected shape \(6,\), got \(2, 6\)"):
        env.step(np.zeros((2, 6)))
    with pytest.raises(ValueError, match="not finite"):
        env.step([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="expected an array of numbers"):
        env.step(["a"] * 6)
    with pytest.raises(ValueError, match="goal"):
        env.reset(seed=0, options={"goal": [0.0, 0.1]})
    with pytest.raises(ValueError, match="unknown options"):
        env.reset(seed=0, options={"gaol": [0.0, 0.1, 0.0]})
    with pytest.raises(ValueError, match="non-negative"):
        env.reset(seed=-1)
    env.reset(seed=0)
    for _ in range(env.task.episode_len):
        env.step(np.zeros(6))
    with pytest.raises(RuntimeError, match="the episode is over"):
        env.step(np.zeros(6))
    venv = lcsrl.TriFingerVectorEnv("cube", num_envs=2, workers=1)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions: expected shape \(2, 6\), got \(3, 6\)"):
        venv.step(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="seed: expected 2"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="num_envs must be at least 1"):
        lcsrl.RawVecEnv("cube", 0)
    with pytest.raises(ValueError, match="unknown scripted policy"):
        lcsrl.ScriptedPolicy("cube", "dance")


@pytest.mark.parametrize("task", ["cube", "mug", "wrench"])
def test_every_steps_reward_is_compute_reward_to_the_bit_and_success_is_fetchs(task):
    # Stable-Baselines3's check_env(env.unwrapped) asserts this equality exactly; FetchPush's
    # success flag is info["is_success"] (float32), and the registry knows the episode length.
    env = gym.make(lcsrl.env_id(task))
    assert env.spec.max_episode_steps == lcsrl.Task(task).episode_len
    u = env.unwrapped
    rng = np.random.default_rng(1)
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        truncated = False
        while not truncated:
            obs, r, _, truncated, info = env.step(env.action_space.sample() if seed % 2 else
                                                  rng.uniform(-0.015, 0.015, 6))
            assert u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == r
            assert isinstance(info["is_success"], np.float32)
            assert info["is_success"] == float(info["success"])
    venv = lcsrl.TriFingerVectorEnv(task, num_envs=3, workers=1)
    obs, _ = venv.reset(seed=2)
    for _ in range(lcsrl.Task(task).episode_len):
        obs, r, _, _, info = venv.step(rng.uniform(-0.015, 0.015, (3, 6)))
        live = ~info["reset"]
        np.testing.assert_array_equal(
            venv.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)[live], r[live])
        assert info["is_success"].dtype == np.float32


def test_actions_are_normalised_by_default_and_metric_on_request():
    # FetchPush's convention, Box(-1, 1, float32), the metric action a × action_bound inside;
    # actions="metric" is the paper's space (metres), what Mpc and ScriptedPolicy return.
    env = gym.make("lcsrl/TriFingerCube-v0")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    metric = gym.make("lcsrl/TriFingerCube-v0", actions="metric")
    b = lcsrl.Task("cube").action_bound
    assert metric.action_space == gym.spaces.Box(-b, b, (6,), np.float64)
    a = np.array([0.5, -1.0, 0.25, 0.0, 1.0, -0.75], dtype=np.float32)
    env.reset(seed=3)
    metric.reset(seed=3)
    for _ in range(5):
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = metric.step(a.astype(np.float64) * b)
        np.testing.assert_array_equal(o1["observation"], o2["observation"])
        assert r1 == r2
    venv = lcsrl.TriFingerVectorEnv("cube", num_envs=2, workers=1)
    assert venv.single_action_space == gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    with pytest.raises(ValueError, match="actions = 'metres'"):
        lcsrl.TriFingerEnv("cube", actions="metres")
