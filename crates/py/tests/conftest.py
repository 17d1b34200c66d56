"""Shared fixtures: the repository, the `lcsrl` binary, the reference example, learned models."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
FIXTURES = ROOT / "crates" / "lcsrl" / "fixtures" / "bench"


def _cargo_built(kind: str, name: str, build: list[str]) -> Path:
    """target/release/<kind>/<name>, built with `cargo build --release <build>` if missing."""
    path = ROOT / "target" / "release" / kind / name
    if not path.is_file():
        subprocess.run(["cargo", "build", "--release", "-q", *build], cwd=ROOT, check=True)
    assert path.is_file(), f"{path} was not built"
    return path


@pytest.fixture(scope="session")
def lcsrl_bin() -> Path:
    """The command line `lcsrl` (target/release/lcsrl, as built by scripts/test.sh)."""
    env = os.environ.get("LCSRL_BIN")
    if env:
        return Path(env)
    return _cargo_built("", "lcsrl", ["-p", "lcsrl"])


@pytest.fixture(scope="session")
def reference_bin() -> Path:
    """crates/py/examples/py_reference.rs: the same computations by the Rust crates alone."""
    return _cargo_built("examples", "py_reference", ["-p", "lcsrl-py", "--example", "py_reference"])


@pytest.fixture(scope="session")
def model_path() -> Path:
    """A learned cube model (an LCS-RL run's model.json)."""
    return FIXTURES / "cube-lcsrl-seed1.model.json"


@pytest.fixture(scope="session", autouse=True)
def _jax_x64():
    try:
        import jax
    except ImportError:  # the JAX tests import it themselves and fail clearly
        return
    jax.config.update("jax_enable_x64", True)
