#!/usr/bin/env bash
# Static checks CI runs before the tests: formatting, clippy with warnings denied (every
# target, every crate), and the API documentation without warnings (broken links included).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --release -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --release
