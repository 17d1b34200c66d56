"""Training and evaluation from Python are the CLI's: the same configuration gives the same
run folder and the same numbers; errors carry the CLI's messages."""

from __future__ import annotations

import json
import subprocess

import pytest

import lcsrl

CONFIG = """
task = "cube"
method = "vio"
[warmup]
random_rollouts = 2
random_epochs = 20
iterations = 1
rollouts_per_iter = 1
epochs_per_iter = 3
[eval]
n_goals = 4
"""

VOLATILE = ("wall_s", "iter_wall_s", "cpu_s", "plan_cpu_ms", "env_cpu_ms")


def _metrics(path):
    out = []
    for line in path.read_text().splitlines():
        m = json.loads(line)
        for k in VOLATILE:
            m.pop(k, None)
        out.append(m)
    return out


def test_train_and_evaluate_match_the_cli(tmp_path, lcsrl_bin):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(CONFIG)
    seen = []
    run = lcsrl.train(tmp_path / "py-run", config=cfg, seed=3, quiet=True, on_iteration=seen.append)
    subprocess.run([str(lcsrl_bin), "train", "--config", str(cfg), "--seed", "3", "--quiet",
                    "--out", str(tmp_path / "cli-run")], check=True, capture_output=True)
    py_dir, cli_dir = tmp_path / "py-run", tmp_path / "cli-run"
    for name in ("config.toml", "model.json", "policy.json"):
        assert (py_dir / name).read_text() == (cli_dir / name).read_text(), name
    assert _metrics(py_dir / "metrics.jsonl") == _metrics(cli_dir / "metrics.jsonl")
    assert [m["iter"] for m in seen] == [m["iter"] for m in run.metrics] == [0, 1]
    assert run.model() == lcsrl.Lcs.load(cli_dir / "model.json")
    # A finished run is refused without resume, as by the CLI.
    with pytest.raises(lcsrl.LcsrlError, match="already holds a run; pass --resume"):
        lcsrl.train(py_dir, config=cfg, seed=3, quiet=True)

    r = lcsrl.evaluate(run.model_path, goals=3, seed=5)
    # MPPI's samples are for an ensemble; the error names the keyword, not the CLI's flag.
    with pytest.raises(lcsrl.LcsrlError, match="^samples is MPPI's"):
        lcsrl.evaluate(run.model_path, goals=1, samples=10)
    out = subprocess.run([str(lcsrl_bin), "eval", "--model", str(cli_dir / "model.json"), "--goals",
                          "3", "--seed", "5", "--json", str(tmp_path / "eval.json")],
                         check=True, capture_output=True)
    cli = json.loads((tmp_path / "eval.json").read_text())
    for k in ("success_rate", "ci95", "mean_pos_err", "mean_yaw_err", "n_goals", "mpc_failures",
              "task", "task_from", "bounds", "mpc"):
        assert r[k] == cli[k], k
    assert r["run"] == str(py_dir)
    assert r["mpc"]["shrink_horizon"] is False
    r = lcsrl.evaluate(run.model_path, goals=3, seed=5, shrink_horizon=True)
    assert r["mpc"]["shrink_horizon"] is True


def test_callback_exception_stops_the_run_and_resume_continues(tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(CONFIG)

    class Stop(Exception):
        pass

    def stop(m):
        raise Stop(f"stop after iteration {m['iter']}")

    with pytest.raises(Stop, match="stop after iteration 0"):
        lcsrl.train(tmp_path / "run", config=cfg, seed=1, quiet=True, on_iteration=stop)
    run = lcsrl.train(tmp_path / "run", resume=True, quiet=True)
    assert [m["iter"] for m in run.metrics] == [0, 1]


def test_errors_carry_the_cli_messages(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(lcsrl.LcsrlError, match="notes.txt"):
        lcsrl.train(tmp_path, quiet=True)
    with pytest.raises(ValueError, match="unknown method"):
        lcsrl.train(tmp_path / "x", method="sgd")
    with pytest.raises(ValueError, match="unknown task 'pyramid'"):
        lcsrl.train(tmp_path / "y", task="pyramid", quiet=True)
    with pytest.raises(lcsrl.LcsrlError, match="holds no checkpoint.json"):
        lcsrl.train(tmp_path / "z", resume=True, quiet=True)
    with pytest.raises(lcsrl.LcsrlError, match="^model .*missing.json: no such file"):
        lcsrl.evaluate(tmp_path / "missing.json", task="cube", goals=1)


def test_evaluate_is_quiet_unless_asked(model_path, capfd):
    r = lcsrl.evaluate(model_path, task="cube", goals=2, seed=1)
    assert 0.0 <= r["success_rate"] <= 1.0
    assert capfd.readouterr().out == ""
    lcsrl.evaluate(model_path, task="cube", goals=2, seed=1, verbose=True)
    assert "success" in capfd.readouterr().out


def test_evaluation_set_is_lcsrl_evals_episodes(tmp_path, model_path):
    """lcsrl.evaluation_set gives `lcsrl eval --seed`'s episodes: the same goals, and the
    same starts through TriFingerEnv.reset (what another library's policy is evaluated on)."""
    import json

    eps = tmp_path / "eps.jsonl"
    lcsrl.evaluate(str(model_path), task="cube", goals=3, seed=100, episodes=str(eps))
    rows = [json.loads(line) for line in eps.read_text().splitlines()]
    env = lcsrl.TriFingerEnv("cube")
    pairs = lcsrl.evaluation_set("cube", 3, 100)
    assert len(pairs) == len(rows) == 3
    for (s, g), row in zip(pairs, rows):
        assert list(g) == row["goal"]
        obs, _ = env.reset(seed=s, options={"goal": g})
        assert obs["observation"].tolist() == row["states"][0]
    with pytest.raises(ValueError, match="n = 0"):
        lcsrl.evaluation_set("cube", 0)
