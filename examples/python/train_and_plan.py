"""Train an LCS contact model for the TriFinger cube from Python, then plan with it.

    .venv/bin/python examples/python/train_and_plan.py [--out runs/py-example] [--quick]

1. a short run of the violation-loss method (the paper's Algorithm 1) through `lcsrl.train`:
   the command line's own `lcsrl train`, with its run folder, progress and summary;
2. the learned model loaded as `lcsrl.Lcs`: its prediction on a simulated transition;
3. the model's LCS-MPC (`lcsrl.Mpc`, with the run's trust-region bounds) driving the
   Gymnasium environment `lcsrl/TriFingerCube-v0` to a goal, and a frame of the result;
4. the MPC's first action as a JAX function, and the gradient of a loss on it with respect
   to the model's parameters Θ (one step of what LCS-RL's PPO does through the MPC).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import lcsrl

QUICK = """
task = "cube"
method = "vio"
[warmup]
iterations = 2
[eval]
n_goals = 10
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/py-example"))
    ap.add_argument("--quick", action="store_true", help="2 iterations instead of the default 35")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()

    # 1. Train (resumable: run again to continue a stopped run).
    run_dir = a.out / "run"
    config = None
    if a.quick:
        config = a.out / "quick.toml"
        config.parent.mkdir(parents=True, exist_ok=True)
        config.write_text(QUICK)
    if (run_dir / "checkpoint.json").exists():
        run = lcsrl.train(run_dir, resume=True)
    else:
        run = lcsrl.train(run_dir, config=config, method="vio", seed=a.seed)
    last = run.metrics[-1]
    print(f"trained {len(run.metrics)} iterations, {last['minutes_of_data']:.1f} min of data, "
          f"success {last['success_rate']}")

    # 2. The learned LCS.
    model = run.model()
    env = gym.make("lcsrl/TriFingerCube-v0", render_mode="rgb_array", actions="metric")  # Mpc.act gives metres
    obs, info = env.reset(seed=7, options={"goal": [0.04, -0.03, 0.3]})
    u = np.full(6, 0.005)
    nxt, *_ = env.step(u)
    pred, lam = model.predict(obs["observation"], u)
    print("one step: simulator vs model, max |Δx| =",
          f"{np.abs(pred - nxt['observation']).max():.2e} m, λ = {np.round(lam, 4)}")

    # 3. Plan with the model's LCS-MPC in the Gymnasium environment.
    mpc = lcsrl.Mpc(model, "cube", bounds=run.policy_path)
    obs, info = env.reset(seed=7, options={"goal": [0.04, -0.03, 0.3]})
    total, truncated = 0.0, False
    while not truncated:
        obs, r, _, truncated, info = env.step(mpc.act(obs["observation"], obs["desired_goal"]))
        total += r
    print(f"MPC episode: return {total:.2f}, final position error {info['pos_err']:.4f} m, "
          f"yaw error {info['yaw_err']:.3f} rad, success {info['success']}, "
          f"MPC failures {mpc.failures}")
    frame = env.render()  # (480, 480, 3) uint8, for a video or a plot
    env.unwrapped.save_frame(a.out / "final.png")
    print(f"wrote {a.out / 'final.png'} ({frame.shape[1]}×{frame.shape[0]} pixels)")
    sol = mpc.solve(obs["observation"], obs["desired_goal"])
    print(f"last plan: {sol.status} in {sol.iterations} iterations, u0 = {np.round(sol.u0, 4)}")

    # 4. The MPC inside a JAX loss.
    try:
        import jax
        import jax.numpy as jnp
    except ImportError:
        print("jax is not installed: skipping the JAX part (pip install 'jax[cpu]')")
        return
    jax.config.update("jax_enable_x64", True)
    import lcsrl.jax as ljax

    f = ljax.mpc_first_action(mpc)
    theta, x, goal = jnp.asarray(model.theta), jnp.asarray(obs["observation"]), jnp.asarray(obs["desired_goal"])
    loss = lambda th: jnp.sum(f(th, x, goal) ** 2)  # noqa: E731
    value, grad = jax.value_and_grad(loss)(theta)
    layout = model.theta_layout()
    by_block = {k: float(jnp.linalg.norm(grad[o:o + n])) for k, (o, n) in layout.items()}
    print(f"JAX: ‖u0‖² = {float(value):.3e}, ‖∂/∂Θ‖ by block:", json.dumps({k: f'{v:.2e}' for k, v in by_block.items()}))


if __name__ == "__main__":
    main()
