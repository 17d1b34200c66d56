"""LCS-RL from Python.

The TriFinger tasks as Gymnasium environments (``lcsrl/TriFingerCube-v0`` and one id per
built-in task; ``lcsrl/TriFinger-v0`` takes any task file), learned linear complementarity
systems (:class:`Lcs`: ``model.json``, LCP prediction, the violation loss and its gradient),
the LCS-MPC (:class:`Mpc`: plans, status, iterations, the VJP of the first action), its JAX
function (:mod:`lcsrl.jax`, imported on demand), and training and evaluation runs
(:func:`train`, :func:`evaluate`) that are the command line's own ``lcsrl train`` and
``lcsrl eval``.

Everything runs in the workspace's Rust crates; errors raise ``ValueError`` (bad shapes,
non-finite values, unknown tasks or settings), ``OSError`` (files), :class:`SolveError`,
:class:`SimulationError` or :class:`LcsrlError` with the Rust messages.
"""

import os as _os
from pathlib import Path as _Path


def _find_object_data() -> None:
    """The YCB objects' convex decompositions (``third_party/ycb``, made by the repository's
    ``scripts/setup.sh``): the Rust library reads ``$LCSRL_YCB_DIR``, else the folder above
    the running executable, which for Python is the interpreter; so the package points it at
    its own copy (``lcsrl/data/ycb``, in the standalone wheel) or at the clone's folder above
    this file. Set ``LCSRL_YCB_DIR`` to override."""
    if "LCSRL_YCB_DIR" in _os.environ:
        return
    # The standalone wheel carries them inside the package (scripts/build_wheel.sh).
    packaged = _Path(__file__).resolve().parent / "data" / "ycb"
    if packaged.is_dir():
        _os.environ["LCSRL_YCB_DIR"] = str(packaged)
        return
    for d in _Path(__file__).resolve().parents:
        if (d / "third_party" / "ycb").is_dir():
            _os.environ["LCSRL_YCB_DIR"] = str(d / "third_party" / "ycb")
            return


_find_object_data()

from ._lcsrl import (  # noqa: E402
    NU,
    NX,
    Lcs,
    LcsrlError,
    Mpc,
    MpcSolution,
    RawEnv,
    RawVecEnv,
    ScriptedPolicy,
    SimulationError,
    SolveError,
    Task,
    __version__,
    evaluation_set,
)
from .envs import ENV_IDS, TriFingerEnv, TriFingerVectorEnv, env_id, register_envs  # noqa: E402
from .training import RunResult, evaluate, train  # noqa: E402

register_envs()

__all__ = [
    "ENV_IDS",
    "NU",
    "NX",
    "Lcs",
    "LcsrlError",
    "Mpc",
    "MpcSolution",
    "RawEnv",
    "RawVecEnv",
    "RunResult",
    "ScriptedPolicy",
    "SimulationError",
    "SolveError",
    "Task",
    "TriFingerEnv",
    "TriFingerVectorEnv",
    "__version__",
    "env_id",
    "evaluate",
    "evaluation_set",
    "register_envs",
    "train",
]
