"""Every public class through pickle and deepcopy: the copy behaves as the original from there on."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import lcsrl


def _both(obj):
    return pickle.loads(pickle.dumps(obj)), copy.deepcopy(obj)


def test_models_tasks_and_planners_round_trip(model_path):
    m = lcsrl.Lcs.load(model_path)
    task = lcsrl.Task("mug")
    mpc = lcsrl.Mpc(m, task, horizon=4, bounds=([-0.01] * 6, [0.01] * 6))
    x, g = np.zeros(9), np.array([0.03, -0.01, 0.2])
    for m2, t2, p2 in zip(_both(m), _both(task), _both(mpc)):
        assert m2 == m and np.array_equal(m2.theta, m.theta)
        assert t2 == task and t2.source == task.source and t2.to_toml() == task.to_toml()
        assert p2.settings().keys() == mpc.settings().keys()
        for k, v in mpc.settings().items():
            assert np.array_equal(p2.settings()[k], v), k
        np.testing.assert_array_equal(p2.solve(x, g).u0, mpc.solve(x, g, warm=False).u0)


def test_exceptions_live_in_lcsrl_and_pickle():
    for cls in (lcsrl.SolveError, lcsrl.SimulationError, lcsrl.LcsrlError):
        assert cls.__module__ == "lcsrl"
        e = pickle.loads(pickle.dumps(cls("it failed")))
        assert type(e) is cls and str(e) == "it failed"


@pytest.mark.parametrize("make", ["class", "gym.make"])
def test_an_environment_mid_episode_copies_to_the_same_future(make):
    env = lcsrl.TriFingerEnv("cube") if make == "class" else gym.make("lcsrl/TriFingerCube-v0")
    env.reset(seed=11)
    rng = np.random.default_rng(2)
    for _ in range(7):
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
    copies = _both(env)
    rest = rng.uniform(-1, 1, (13, 6)).astype(np.float32)
    runs = []
    for e in (env, *copies):
        runs.append([e.step(a) for a in rest])
    for other in runs[1:]:
        for (o1, r1, *_ , i1), (o2, r2, *_, i2) in zip(runs[0], other):
            np.testing.assert_array_equal(o1["observation"], o2["observation"])
            assert r1 == r2 and i1["success"] == i2["success"]
    # A fresh environment and one never reset copy too.
    fresh = pickle.loads(pickle.dumps(lcsrl.TriFingerEnv("mug", actions="metric")))
    assert fresh.actions == "metric" and fresh.task.name == "mug"


def test_a_vector_environment_copies_across_autoresets():
    venv = lcsrl.TriFingerVectorEnv("cube", num_envs=2, workers=1)
    venv.reset(seed=5)
    rng = np.random.default_rng(3)
    n = venv.task.episode_len
    for _ in range(n + 3):  # past an autoreset
        venv.step(rng.uniform(-1, 1, (2, 6)))
    copies = _both(venv)
    rest = rng.uniform(-1, 1, (6, 2, 6))
    runs = [[e.step(a) for a in rest] for e in (venv, *copies)]
    for other in runs[1:]:
        for (o1, r1, *_), (o2, r2, *_) in zip(runs[0], other):
            np.testing.assert_array_equal(o1["observation"], o2["observation"])
            np.testing.assert_array_equal(r1, r2)
