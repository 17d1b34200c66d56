"""The Stable-Baselines3 adapter (lcsrl.sb3) with SB3 itself: skipped where SB3 is not
installed (CI: its torch is several GB; `pip install 'lcsrl[sb3]'` to run these)."""

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO, SAC, HerReplayBuffer  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from lcsrl import TriFingerVectorEnv  # noqa: E402
from lcsrl.sb3 import TriFingerSB3VecEnv  # noqa: E402


def test_the_adapter_follows_sb3s_conventions_and_the_gymnasium_env():
    n = 2
    env = TriFingerSB3VecEnv("cube", num_envs=n, workers=1)
    ref = TriFingerVectorEnv("cube", num_envs=n, workers=1)
    env.seed(7)
    obs = env.reset()
    robs, _ = ref.reset(seed=7)
    for k in obs:
        assert np.array_equal(obs[k], robs[k])
    T = env.task.episode_len
    rng = np.random.default_rng(0)
    for t in range(T):
        a = rng.uniform(-1, 1, size=(n, 6)).astype(np.float32)
        obs, r, d, infos = env.step(a)
        robs, rr, _, rtrunc, rinfo = ref.step(a)
        assert np.array_equal(r, rr.astype(np.float32))
        assert np.array_equal(d, rtrunc)
        for i in range(n):
            assert infos[i]["is_success"] == rinfo["is_success"][i]
            # HER's call: the reward of each stored transition, to the bit.
            again = env.env_method(
                "compute_reward",
                obs["achieved_goal"][i : i + 1] if not d[i] else infos[i]["terminal_observation"]["achieved_goal"][None],
                robs["desired_goal"][i : i + 1],
                [infos[i]],
                indices=[0],
            )[0]
            assert np.float32(again[0]) == r[i]
    assert d.all()
    for i in range(n):
        term = infos[i]["terminal_observation"]
        assert np.array_equal(term["observation"], robs["observation"][i])
        assert np.array_equal(term["desired_goal"], robs["desired_goal"][i])
        assert infos[i]["TimeLimit.truncated"]
    # SB3's observation after the last step is the next episode's first (seed + N).
    nxt = ref.step(np.zeros((n, 6), np.float32))[0]
    assert np.array_equal(obs["observation"], nxt["observation"])


def test_sac_with_her_and_ppo_learn_through_the_adapter():
    env = VecMonitor(TriFingerSB3VecEnv("cube", num_envs=2, workers=1))
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"copy_info_dict": True},
        learning_starts=60,
        batch_size=32,
        seed=0,
        verbose=0,
    )
    model.learn(200)
    assert len(model.ep_success_buffer) > 0
    sparse = TriFingerSB3VecEnv("cube", num_envs=2, workers=1, reward_type="sparse")
    model = SAC(
        "MultiInputPolicy", sparse, replay_buffer_class=HerReplayBuffer,
        learning_starts=60, batch_size=32, seed=0, verbose=0,
    )
    model.learn(120)
    ppo = PPO("MultiInputPolicy", VecMonitor(TriFingerSB3VecEnv("cube", num_envs=2, workers=1)),
              n_steps=40, batch_size=40, n_epochs=1, seed=0, verbose=0)
    ppo.learn(80)
    a, _ = ppo.predict(env.reset(), deterministic=True)
    assert a.shape == (2, 6) and np.all(np.abs(a) <= 1)


def test_dense_her_without_infos_says_what_to_pass():
    env = TriFingerSB3VecEnv("cube", num_envs=2, workers=1)
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                learning_starts=50, batch_size=16, seed=0, verbose=0)
    with pytest.raises(ValueError, match="copy_info_dict"):
        model.learn(80)


def test_sb3_check_env_passes_on_every_id():
    import gymnasium as gym
    from stable_baselines3.common.env_checker import check_env

    import lcsrl

    for eid in [*lcsrl.ENV_IDS, "lcsrl/TriFinger-v0"]:
        for reward_type in ("dense", "sparse"):
            env = gym.make(eid, reward_type=reward_type)
            check_env(env.unwrapped, warn=True)  # raises on a violation
            env.close()


def test_her_with_sb3_defaults_on_the_sparse_reward_logs_a_success_rate():
    env = VecMonitor(TriFingerSB3VecEnv("cube", num_envs=2, workers=1, reward_type="sparse"))
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                learning_starts=60, batch_size=32, seed=1, verbose=0)
    model.learn(160)
    assert len(model.ep_success_buffer) > 0
    assert all(s in (0.0, 1.0) for s in model.ep_success_buffer)
