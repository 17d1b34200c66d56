"""Same-step autoreset of the Rust vector environment, and the sparse reward option."""

import numpy as np
import pytest

import lcsrl
from lcsrl import RawVecEnv, TriFingerEnv, TriFingerVectorEnv


def _actions(n, t, seed=0):
    rng = np.random.default_rng(seed + t)
    return rng.uniform(-0.015, 0.015, size=(n, 6))


def test_same_step_autoreset_is_next_step_shifted():
    """The same episodes (seeds s, then s + N) in both modes: same-step returns the next x0 at
    the last step, with the last state and goal in final_obs/final_goal; next-step returns
    them one step apart."""
    n, T = 2, lcsrl.Task("cube").episode_len
    nxt = RawVecEnv("cube", n, workers=1)
    same = RawVecEnv("cube", n, workers=1, autoreset="same-step")
    assert same.autoreset == "same-step" and nxt.autoreset == "next-step"
    nxt.reset([5, 6])
    same.reset([5, 6])
    g0 = same.goals().copy()
    for t in range(T):
        a = _actions(n, t)
        xn, rn, dn, infon = nxt.step(a)
        xs, rs, ds, infos = same.step(a)
        assert np.array_equal(rn, rs) and np.array_equal(dn, ds)
        if t < T - 1:
            assert np.array_equal(xn, xs)
            assert np.isnan(infos["final_obs"]).all()
    assert dn.all()
    # The episode's last state and goal, then the next episode's start.
    assert np.array_equal(infos["final_obs"], xn)
    assert np.array_equal(infos["final_goal"], g0)
    xr, rr, _, inr = nxt.step(_actions(n, T))
    assert inr["reset"].all() and (rr == 0).all()
    assert np.array_equal(xs, xr)
    assert np.array_equal(infos["goal"], inr["goal"])
    # And they go on alike.
    a = _actions(n, T + 1)
    assert np.array_equal(nxt.step(a)[0], same.step(a)[0])


def test_autoreset_is_checked():
    with pytest.raises(ValueError, match='autoreset = "both"'):
        RawVecEnv("cube", 2, autoreset="both")


def test_sparse_reward_is_compute_reward_without_info():
    env = TriFingerEnv("cube", reward_type="sparse")
    obs, _ = env.reset(seed=3)
    seen = set()
    for t in range(env.task.episode_len):
        obs, r, _, trunc, info = env.step(np.zeros(6))
        assert r == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
        assert r == (0.0 if info["success"] else -1.0)
        seen.add(r)
    assert trunc
    # A goal at the achieved pose is reached: relabelled to it, the reward is 0.
    ag = obs["achieved_goal"]
    assert env.compute_reward(ag, ag, None) == 0.0
    batch = env.compute_reward(np.stack([ag, ag + 1.0]), np.stack([ag, ag]), [{}, {}])
    assert batch.tolist() == [0.0, -1.0]
    with pytest.raises(ValueError, match="reward_type = 'binary'"):
        TriFingerEnv("cube", reward_type="binary")


def test_dense_compute_reward_without_info_says_what_to_pass():
    env = TriFingerEnv("cube")
    obs, _ = env.reset(seed=1)
    with pytest.raises(ValueError, match="copy_info_dict"):
        env.compute_reward(obs["achieved_goal"][None], obs["desired_goal"][None], [{}])


def test_sparse_vector_env_matches_single_envs():
    n = 2
    venv = TriFingerVectorEnv("cube", num_envs=n, workers=1, reward_type="sparse")
    envs = [TriFingerEnv("cube", reward_type="sparse") for _ in range(n)]
    venv.reset(seed=10)
    for i, e in enumerate(envs):
        e.reset(seed=10 + i)
    for t in range(venv.task.episode_len):
        a = _actions(n, t)
        obs, r, _, _, info = venv.step(a)
        for i, e in enumerate(envs):
            _, ri, _, _, _ = e.step(a[i])
            assert r[i] == ri
    # The autoreset step is no transition: reward 0.
    _, r, _, _, info = venv.step(_actions(n, 99))
    assert info["reset"].all() and (r == 0).all()
