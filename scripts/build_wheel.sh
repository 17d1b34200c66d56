#!/usr/bin/env bash
# The standalone wheel of the Python package `lcsrl` (issue 41): installs into an environment
# without this clone. MuJoCo comes from the `mujoco==3.17.0` package it depends on (the
# extension's rpath is $ORIGIN/../mujoco, that package's folder in site-packages); the YCB
# objects' decomposed meshes (third_party/ycb, ~100 KB) ride inside the package
# (lcsrl/data/ycb); IPOPT is left out (the native solver needs none; solver="ipopt" then says
# how to get it). auditwheel warns that libmujoco.so.3.17.0 is not bundled: it is the mujoco
# package's, loaded from there. Usage: bash scripts/build_wheel.sh [OUT_DIR]   (default target/wheels-standalone)
# Prints the wheel's path on its last line.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
OUT="${1:-target/wheels-standalone}"
bash scripts/setup.sh >&2
bash scripts/setup_python.sh >&2   # maturin in .venv
DATA=crates/py/python/lcsrl/data
# The meshes join the package for this build only (the clone's own install reads third_party/).
trap 'rm -rf "$DATA"' EXIT
rm -rf "$DATA" && mkdir -p "$DATA/ycb"
cp third_party/ycb/*.json "$DATA/ycb/"
rm -rf "$OUT" && mkdir -p "$OUT"
(cd crates/py && LCSRL_WHEEL_RPATH='$ORIGIN/../mujoco' ../../.venv/bin/maturin build --release \
    --no-default-features --features extension-module --auditwheel warn --strip --out "../../$OUT" >&2)
ls "$OUT"/lcsrl-*.whl
