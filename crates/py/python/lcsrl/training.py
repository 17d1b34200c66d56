"""Training and evaluation runs: the command line's own ``lcsrl train`` and ``lcsrl eval``.

The same configuration (a TOML file of ``config.toml``'s keys, or the defaults), the same run
folder (``config.toml``, ``metrics.jsonl``, ``model.json``, ``models/``, ``policy.json``,
``curve.png``, ``checkpoint.json``, under the same folder rules and lock), the same progress
bar on stderr and the same summary on stdout.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from . import _lcsrl
from ._lcsrl import Lcs

__all__ = ["RunResult", "evaluate", "train"]

PathLike = str | os.PathLike


@dataclass
class RunResult:
    """A run folder after :func:`train`."""

    #: The run folder.
    out: Path
    #: One dict per iteration (the lines of ``metrics.jsonl``).
    metrics: list[dict[str, Any]] = field(default_factory=list)

    @property
    def model_path(self) -> Path:
        return self.out / "model.json"

    @property
    def policy_path(self) -> Path:
        """The MPC's input bounds of the latest iteration (``policy.json``)."""
        return self.out / "policy.json"

    @property
    def config_path(self) -> Path:
        return self.out / "config.toml"

    def model(self) -> Lcs:
        """The latest learned LCS (``model.json``)."""
        return Lcs.load(self.model_path)

    @classmethod
    def load(cls, out: PathLike) -> "RunResult":
        out = Path(out)
        path = out / "metrics.jsonl"
        metrics = []
        if path.is_file():
            metrics = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        return cls(out=out, metrics=metrics)


def _print_iteration(m: dict[str, Any]) -> None:
    sr = m.get("success_rate")
    success = "-" if sr is None else f"{100 * sr:.0f}%"
    print(
        f"iteration {m.get('iter')}: {m.get('minutes_of_data', 0):.1f} min of data, "
        f"success {success}, train loss {m.get('train_loss', float('nan')):.3e}",
        file=sys.stderr,
        flush=True,
    )


def train(
    out: PathLike,
    *,
    task: str | None = None,
    method: str | None = None,
    seed: int | None = None,
    config: PathLike | None = None,
    resume: bool = False,
    init_model: PathLike | None = None,
    quiet: bool = False,
    on_iteration: Callable[[dict[str, Any]], None] | None = None,
) -> RunResult:
    """``lcsrl train --out OUT [--task] [--method] [--seed] [--config] [--resume]
    [--init-model] [--quiet]``: a training run in the folder ``out``.

    ``method``: ``vio``, ``lcs-rl``, ``ppo`` or ``pddm``. Progress: the CLI's bar on stderr
    when it is a terminal; otherwise (and unless ``quiet``) one line per iteration on stderr.
    ``on_iteration(metrics)`` is called after every saved iteration with that iteration's
    ``metrics.jsonl`` entry; an exception it raises, or Ctrl-C, stops the run after that
    iteration, and ``train(out, resume=True)`` continues it. Errors (a foreign folder, a bad
    configuration, an unknown task, a locked run) raise with the CLI's message.
    """
    show_lines = not quiet and not sys.stderr.isatty()

    def callback(line: str) -> None:
        m = json.loads(line)
        if show_lines:
            _print_iteration(m)
        if on_iteration is not None:
            on_iteration(m)

    _lcsrl.train(
        os.fspath(out),
        task=task,
        method=method,
        seed=seed,
        config=None if config is None else os.fspath(config),
        resume=resume,
        init_model=None if init_model is None else os.fspath(init_model),
        quiet=quiet,
        on_iteration=callback,
    )
    return RunResult.load(out)


def evaluate(
    model: PathLike,
    *,
    task: str | None = None,
    other_task: bool = False,
    goals: int = 1000,
    seed: int = 0,
    bounds: PathLike | None = None,
    config: PathLike | None = None,
    solver: str | None = None,
    horizon: int | None = None,
    samples: int | None = None,
    shrink_horizon: bool = False,
    json_path: PathLike | None = None,
    episodes: PathLike | None = None,
    verbose: bool = False,
) -> dict[str, Any]:
    """``lcsrl eval --model MODEL ...``: the success of a learned model's planner on
    ``goals`` seeded goals, with the task, ``[mpc]`` settings and bounds of the model's run
    folder (as the CLI resolves them). Returns the CLI's JSON record
    (``success_rate``, ``ci95``, ``mean_pos_err``, ``mean_yaw_err``, ``n_goals``,
    ``mpc_failures``, and where each setting came from); also written to ``json_path``.
    ``shrink_horizon=True`` is the CLI's ``--shrink-horizon`` (step t plans min(H, T − t)
    steps ahead); ``samples`` is MPPI's candidates for a PDDM ensemble (``--samples``).
    ``verbose=True`` also prints the CLI's summary. Errors name these keywords."""
    text = _lcsrl.evaluate(
        os.fspath(model),
        task=task,
        other_task=other_task,
        goals=goals,
        seed=seed,
        bounds=None if bounds is None else os.fspath(bounds),
        config=None if config is None else os.fspath(config),
        solver=solver,
        horizon=horizon,
        samples=samples,
        shrink_horizon=shrink_horizon,
        json=None if json_path is None else os.fspath(json_path),
        episodes=None if episodes is None else os.fspath(episodes),
        verbose=verbose,
    )
    return json.loads(text)
