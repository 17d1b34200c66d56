"""The JAX function of the MPC's first action: JAX's own gradient check (reverse mode),
jit, vmap, and a gradient step inside a JAX loss."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import lcsrl
import lcsrl.jax as ljax


@pytest.fixture(scope="module")
def setup(model_path):
    jax.config.update("jax_enable_x64", True)
    m = lcsrl.Lcs.load(model_path)
    # Wide input bounds: no bound active, so u₀* is smooth in (Θ, x, goal) around the point.
    mpc = lcsrl.Mpc(m, "cube", bounds=([-1.0] * 6, [1.0] * 6))
    env = lcsrl.TriFingerEnv("cube")
    obs, _ = env.reset(seed=3)
    x = jnp.asarray(obs["observation"])
    goal = jnp.asarray([0.04, -0.03, 0.2])
    return mpc, ljax.mpc_first_action(mpc), jnp.asarray(m.theta), x, goal


def test_forward_is_the_mpc_first_action(setup):
    mpc, f, theta, x, goal = setup
    u0 = f(theta, x, goal)
    assert u0.shape == (6,) and u0.dtype == jnp.float64
    np.testing.assert_array_equal(np.asarray(u0), mpc.solve(np.asarray(x), np.asarray(goal), warm=False).u0)
    np.testing.assert_array_equal(np.asarray(jax.jit(f)(theta, x, goal)), np.asarray(u0))


def test_check_grads_reverse_mode(setup):
    _, f, theta, x, goal = setup
    # JAX's check: the custom VJP against central finite differences of the re-solved MPC
    # along random directions in (Θ, x, goal).
    check_grads(f, (theta, x, goal), order=1, modes=["rev"], eps=1e-6, atol=1e-4, rtol=1e-4)


def test_vmap_and_a_jax_loss(setup):
    mpc, f, theta, x, goal = setup
    xs = jnp.stack([x, x + 1e-3])
    us = jax.vmap(f, in_axes=(None, 0, None))(theta, xs, goal)
    np.testing.assert_array_equal(np.asarray(us[0]), np.asarray(f(theta, x, goal)))

    target = jnp.full(6, 0.002)

    def loss(th):
        return jnp.sum((f(th, x, goal) - target) ** 2)

    g = jax.grad(loss)(theta)
    assert g.shape == theta.shape and bool(jnp.all(jnp.isfinite(g)))
    g_np = mpc.first_action_vjp(np.asarray(theta), np.asarray(x), np.asarray(goal),
                                2 * (np.asarray(f(theta, x, goal)) - np.asarray(target)))[0]
    np.testing.assert_allclose(np.asarray(g), g_np, rtol=1e-12, atol=1e-15)
    # A small step along −g lowers the loss.
    step = 1e-3 / float(jnp.linalg.norm(g))
    assert loss(theta - step * g) < loss(theta)


def test_bad_shapes_raise(setup):
    _, f, theta, x, goal = setup
    with pytest.raises(ValueError, match=r"goal: expected shape \(3,\)"):
        f(theta, x, goal[:2])
