#!/usr/bin/env bash
# The whole test suite: set-up (idempotent), then the README's test command, then the Python
# package's tests (its virtual environment and extension by scripts/setup_python.sh), then the
# standalone wheel (scripts/test_wheel.sh).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo test --workspace --release
bash scripts/setup_python.sh
LCSRL_BIN="$PWD/target/release/lcsrl" .venv/bin/python -m pytest crates/py/tests -q
# The standalone wheel, installed into a fresh environment outside the clone.
bash scripts/test_wheel.sh
