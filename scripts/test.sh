#!/usr/bin/env bash
# The whole test suite: set-up (idempotent), then the README's test command.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo test --workspace --release
