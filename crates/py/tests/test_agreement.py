"""The Python package and the Rust crates agree on the same inputs: the violation loss, its
gradient, the LCS prediction, and the LCS-MPC (first actions cold and warm, iterations, the VJP
with respect to Θ, x and the goal), against crates/py/examples/py_reference.rs."""

from __future__ import annotations

import json
import subprocess

import numpy as np

import lcsrl


def _reference(reference_bin, request):
    out = subprocess.run([str(reference_bin)], input=json.dumps(request), capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout)


def test_python_and_rust_agree(reference_bin, model_path):
    m = lcsrl.Lcs.load(model_path)
    rng = np.random.default_rng(7)
    # Transitions from the simulator, with a few random inputs.
    env = lcsrl.TriFingerEnv("cube", actions="metric")
    xs, us, xns = [], [], []
    for seed in (2, 3):
        obs, _ = env.reset(seed=seed)
        for _ in range(env.task.episode_len):
            u = rng.uniform(-0.015, 0.015, size=6)
            nxt, *_ = env.step(u)
            xs.append(obs["observation"]), us.append(u), xns.append(nxt["observation"])
            obs = nxt
    x, u, xn = np.array(xs), np.array(us), np.array(xns)
    states = x[::8][:5]
    goals = rng.uniform([-0.06, -0.06, -0.5], [0.06, 0.06, 0.5], size=(len(states), 3))
    w = rng.normal(size=6)
    lo, hi = [-0.015] * 6, [0.015] * 6
    ref = _reference(reference_bin, {
        "model": model_path.read_text(), "x": x.tolist(), "u": u.tolist(), "x_next": xn.tolist(),
        "xi": 1e-2, "gamma": 1e-1, "task": "cube", "horizon": 5, "lo": lo, "hi": hi,
        "states": states.tolist(), "goals": goals.tolist(), "w": w.tolist(),
    })
    # The same library calls on the same numbers: bit for bit.
    loss, grad = m.violation_loss_and_grad(x, u, xn, xi=1e-2, gamma=1e-1)
    assert loss == ref["loss"]
    np.testing.assert_array_equal(grad, ref["grad"])
    px, plam = m.predict(x, u)
    np.testing.assert_array_equal(px, ref["pred_x"])
    np.testing.assert_array_equal(plam, ref["pred_lam"])

    mpc = lcsrl.Mpc(m, "cube", horizon=5, bounds=(lo, hi))
    for s, g, r in zip(states, goals, ref["cold"]):
        sol = mpc.solve(s, g, warm=False)
        np.testing.assert_array_equal(sol.u0, r["u0"])
        assert sol.iterations == r["iterations"] and sol.objective == r["objective"]
        gt, gx, gg = sol.vjp(w)
        np.testing.assert_array_equal(gt, r["vjp_theta"])
        np.testing.assert_array_equal(gx, r["vjp_x"])
        gref = np.array(r["vjp_x_ref"])  # x_ref = (gx, gy, yaw, gx, gy, gx, gy, gx, gy)
        np.testing.assert_allclose(gg, [gref[[0, 3, 5, 7]].sum(), gref[[1, 4, 6, 8]].sum(), gref[2]], rtol=1e-14, atol=1e-18)
        # The pure function of (Θ, x, goal) behind the JAX function: the same cold solve.
        np.testing.assert_array_equal(mpc.first_action(m.theta, s, g), r["u0"])
        fgt, fgx, fgg = mpc.first_action_vjp(m.theta, s, g, w)
        np.testing.assert_array_equal(fgt, gt)
        np.testing.assert_array_equal(fgx, gx)
        np.testing.assert_array_equal(fgg, gg)
    mpc.reset()
    for s, g, r in zip(states, goals, ref["warm_u0"]):
        np.testing.assert_array_equal(mpc.solve(s, g).u0, r)
