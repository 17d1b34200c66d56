#!/usr/bin/env bash
# The Python package `lcsrl` (crates/py) in a virtual environment, idempotent and fast when
# done:
#  1. .venv/ (ignored by git) from python3 (>= 3.11), with Debian's python3-venv if missing;
#  2. the packages of scripts/python-requirements.txt from PyPI, once per change of that file;
#  3. the extension built and installed by `maturin develop --release` (editable: the
#     pure-Python layer is read from crates/py/python), skipped when the installed extension is
#     newer than every Rust source, Cargo.toml, Cargo.lock and the Python layer.
# Afterwards: .venv/bin/python -c 'import lcsrl'. Called by scripts/test.sh.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
REQS="$ROOT/scripts/python-requirements.txt"
PY="${PYTHON:-python3}"
NICE=()
[ -n "${LCSRL_NICE:-}" ] && NICE=(nice -n "$LCSRL_NICE")

# --- 1. the virtual environment -----------------------------------------------------------
if [ ! -x "$VENV/bin/python" ]; then
    if ! "$PY" -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null; then
        echo "setup_python: $PY is missing or older than 3.11" >&2
        exit 1
    fi
    if ! "$PY" -m venv "$VENV" 2>/dev/null; then
        rm -rf "$VENV"
        echo "setup_python: installing Debian's python3-venv"
        SUDO=""
        [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends python3-venv
        "$PY" -m venv "$VENV"
    fi
fi
VPY="$VENV/bin/python"

# --- 2. packages from PyPI ----------------------------------------------------------------
STAMP="$VENV/.requirements.sha256"
WANT="$(sha256sum "$REQS" | cut -d' ' -f1)"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$WANT" ]; then
    echo "setup_python: installing $(grep -cv '^\s*\(#\|$\)' "$REQS") packages into .venv from PyPI"
    "$VPY" -m pip install -q --disable-pip-version-check --upgrade pip
    "$VPY" -m pip install -q --disable-pip-version-check -r "$REQS"
    echo "$WANT" > "$STAMP"
fi

# --- 3. the extension ---------------------------------------------------------------------
SO="$(ls "$ROOT"/crates/py/python/lcsrl/_lcsrl*.so 2>/dev/null | head -n1 || true)"
stale=1
if [ -n "$SO" ] && "$VPY" -c 'import lcsrl' 2>/dev/null; then
    newer="$(find "$ROOT/crates" "$ROOT/Cargo.toml" "$ROOT/Cargo.lock" \
        \( -name '*.rs' -o -name 'Cargo.toml' -o -name 'Cargo.lock' -o -name '*.toml' -o -name '*.json' \) \
        -newer "$SO" -print -quit)"
    [ -z "$newer" ] && stale=0
fi
if [ "$stale" -eq 1 ]; then
    echo "setup_python: building the extension (maturin develop --release)"
    (cd "$ROOT/crates/py" && VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH" \
        "${NICE[@]}" "$VENV/bin/maturin" develop --release -q)
fi
