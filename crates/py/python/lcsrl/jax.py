"""The LCS-MPC's first action as a differentiable JAX function.

>>> import jax, jax.numpy as jnp
>>> jax.config.update("jax_enable_x64", True)          # the MPC works in float64
>>> mpc = lcsrl.Mpc(lcsrl.Lcs.load("model.json"), "cube")
>>> f = lcsrl.jax.mpc_first_action(mpc)
>>> u0 = f(theta, x, goal)                              # (6,)
>>> g = jax.grad(lambda th: jnp.sum(f(th, x, goal) ** 2))(theta)

``f(theta, x, goal)`` is u₀*(Θ, x, goal): a cold solve of the MPC of ``mpc`` (its task's
cost, horizon, ε, solver and input bounds) with the model's Θ replaced by ``theta``
(``Lcs.theta``'s layout). Its custom VJP is the implicit-function theorem's (the KKT
sensitivities of ``mpc::vjp_theta_x0``) with respect to Θ, the state x and the goal; input
bounds that are active at the solution pin their components (zero sensitivity there). The
forward and backward passes call Rust through ``jax.pure_callback`` (``vmap`` runs them
sequentially); the backward pass re-uses the forward solve. A solve that does not converge
raises :class:`lcsrl.SolveError`. Without ``jax_enable_x64`` the callbacks still compute in
float64 but return float32.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._lcsrl import NU, NX, Mpc

__all__ = ["mpc_first_action"]


def mpc_first_action(mpc: Mpc) -> Callable[[jax.Array, jax.Array, jax.Array], jax.Array]:
    """The JAX function ``(theta, x, goal) -> u0`` of ``mpc`` (see the module doc)."""
    n = mpc.model.n_params

    def _check(theta, x, goal):
        for name, a, size in (("theta", theta, n), ("x", x, NX), ("goal", goal, 3)):
            if jnp.shape(a) != (size,):
                raise ValueError(f"{name}: expected shape ({size},), got {jnp.shape(a)}")

    def _forward(theta, x, goal):
        dtype = jnp.result_type(theta)
        out = jax.ShapeDtypeStruct((NU,), dtype)

        def cb(t, xx, g):
            return np.asarray(mpc.first_action(np.asarray(t, np.float64), np.asarray(xx, np.float64),
                                               np.asarray(g, np.float64)), dtype=dtype)

        return jax.pure_callback(cb, out, theta, x, goal, vmap_method="sequential")

    @jax.custom_vjp
    def f(theta, x, goal):
        _check(theta, x, goal)
        return _forward(theta, x, goal)

    def fwd(theta, x, goal):
        _check(theta, x, goal)
        return _forward(theta, x, goal), (theta, x, goal)

    def bwd(res, w):
        theta, x, goal = res
        shapes = (
            jax.ShapeDtypeStruct(jnp.shape(theta), jnp.result_type(theta)),
            jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x)),
            jax.ShapeDtypeStruct(jnp.shape(goal), jnp.result_type(goal)),
        )

        def cb(t, xx, g, ww):
            gt, gx, gg = mpc.first_action_vjp(
                np.asarray(t, np.float64), np.asarray(xx, np.float64),
                np.asarray(g, np.float64), np.asarray(ww, np.float64),
            )
            return (np.asarray(gt, shapes[0].dtype), np.asarray(gx, shapes[1].dtype),
                    np.asarray(gg, shapes[2].dtype))

        return jax.pure_callback(cb, shapes, theta, x, goal, w, vmap_method="sequential")

    f.defvjp(fwd, bwd)
    return f
