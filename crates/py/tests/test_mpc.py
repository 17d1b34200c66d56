"""The LCS-MPC from Python: plans, status, VJPs, the policy's fallback, bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lcsrl


@pytest.fixture()
def mpc(model_path):
    return lcsrl.Mpc(lcsrl.Lcs.load(model_path), "cube")


def test_solve_gives_the_plan(mpc):
    env = lcsrl.TriFingerEnv("cube")
    obs, _ = env.reset(seed=4)
    sol = mpc.solve(obs["observation"], obs["desired_goal"])
    assert sol.status in ("optimal", "acceptable")
    assert sol.iterations > 0 and sol.horizon == 5
    assert sol.u.shape == (5, 6) and sol.x.shape == (6, 9) and sol.lam.shape == (5, 5)
    np.testing.assert_array_equal(sol.u[0], sol.u0)
    np.testing.assert_array_equal(sol.x[0], obs["observation"])
    assert np.all(np.abs(sol.u0) <= 0.015 + 1e-12)
    assert max(sol.residuals.values()) < 1e-6
    jac = sol.jacobian_theta()
    w = np.arange(6.0) - 2.5
    np.testing.assert_allclose(w @ jac, sol.vjp(w)[0], rtol=1e-10, atol=1e-12)


def test_closed_loop_with_act(mpc):
    env = lcsrl.TriFingerEnv("cube", actions="metric")
    obs, _ = env.reset(seed=9)
    mpc.reset()
    truncated = False
    while not truncated:
        obs, r, _, truncated, info = env.step(mpc.act(obs["observation"], obs["desired_goal"]))
    assert mpc.failures == 0
    assert info["pos_err"] < 0.1


def test_bounds_and_settings(model_path, tmp_path):
    m = lcsrl.Lcs.load(model_path)
    policy = tmp_path / "policy.json"
    policy.write_text('{"lo": [-0.01, -0.01, -0.01, -0.01, -0.01, -0.01], "hi": [0.01, 0.01, 0.01, 0.01, 0.01, 0.01]}')
    a = lcsrl.Mpc(m, "cube", bounds=policy, horizon=3, solver="ipopt")
    s = a.settings()
    assert s["horizon"] == 3 and s["solver"] == "ipopt"
    np.testing.assert_array_equal(s["bounds_hi"], [0.01] * 6)
    b = lcsrl.Mpc(m, "cube", bounds={"lo": [-0.01] * 6, "hi": [0.01] * 6}, horizon=3)
    x, g = np.zeros(9), np.array([0.03, 0.0, 0.1])
    ua, ub = a.solve(x, g).u0, b.solve(x, g).u0
    np.testing.assert_allclose(ua, ub, atol=1e-6)  # IPOPT and the native solver


def test_bad_inputs_raise_clear_errors(mpc, model_path):
    m = lcsrl.Lcs.load(model_path)
    with pytest.raises(ValueError, match=r"x: expected shape \(9,\), got \(8,\)"):
        mpc.solve(np.zeros(8), np.zeros(3))
    with pytest.raises(ValueError, match="x: entry 1 is not finite"):
        mpc.solve([0, np.nan, 0, 0, 0, 0, 0, 0, 0], np.zeros(3))
    with pytest.raises(ValueError, match=r"goal: expected shape \(3,\)"):
        mpc.solve(np.zeros(9), np.zeros(2))
    with pytest.raises(ValueError, match=r"w: expected shape \(6,\)"):
        mpc.solve(np.zeros(9), np.zeros(3)).vjp(np.zeros(5))
    with pytest.raises(ValueError, match="lower 0.1 is not below upper 0.1"):
        lcsrl.Mpc(m, "cube", bounds=([0.1] * 6, [0.1] * 6))
    with pytest.raises(ValueError, match="unknown solver"):
        lcsrl.Mpc(m, "cube", solver="cvxpy")
    with pytest.raises(ValueError, match="epsilon = -1: must be a finite number in"):
        lcsrl.Mpc(m, "cube", epsilon=-1.0)
    with pytest.raises(ValueError, match="nx = 9, nu = 6"):
        lcsrl.Mpc(lcsrl.Lcs.random(4, 2, 3), "cube")
    with pytest.raises(ValueError, match="unknown task 'pyramid'"):
        lcsrl.Mpc(m, "pyramid")
    with pytest.raises(ValueError, match="horizon = 0"):
        lcsrl.Mpc(m, "cube", horizon=0)
    with pytest.raises(ValueError, match=r"theta: expected shape \(314,\)"):
        mpc.first_action(np.zeros(5), np.zeros(9), np.zeros(3))


def test_a_failed_solve_raises_solve_error(model_path):
    m = lcsrl.Lcs.load(model_path)
    # A wildly scaled model: the solver does not converge from any of its starts.
    bad = m.with_theta(m.theta * 1e6)
    mpc = lcsrl.Mpc(bad, "cube")
    with pytest.raises(lcsrl.SolveError):
        for seed in range(20):
            mpc.solve(np.full(9, 0.01 * seed), np.array([0.05, 0.05, 0.5]), warm=False)


def test_a_policy_file_with_learned_cost_weights_plans_with_them(model_path, tmp_path):
    # A run with ppo.learn_cost keeps the planner's weights beside its bounds (plan_cost of
    # policy.json), which `lcsrl eval` plans with; so does Mpc(bounds=policy.json).
    model = lcsrl.Lcs.load(model_path)
    box = {"lo": [-0.015] * 6, "hi": [0.015] * 6}
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps(box))
    costly = dict(box)
    costly["plan_cost"] = {
        "tip_obj": 10.0, "obj_pos": 200.0, "obj_yaw": 0.3, "u": 2.0e6,
        "final_tip_obj": 6.0, "final_obj_pos": 200.0, "final_obj_yaw": 1.5,
    }
    learned = tmp_path / "policy.json"
    learned.write_text(json.dumps(costly))
    x, g = np.zeros(9), np.array([0.05, 0.0, 0.3])
    u_plain = lcsrl.Mpc(model, "cube", bounds=plain).solve(x, g).u0
    u_learned = lcsrl.Mpc(model, "cube", bounds=learned).solve(x, g).u0
    # 10 000 times the task's weight on u: the plan barely moves.
    assert np.linalg.norm(u_learned) < 0.1 * np.linalg.norm(u_plain)
