#!/usr/bin/env bash
# One-time set-up, idempotent and fast when already done:
#  1. Debian packages (IPOPT for the mpc crate, a font for plots, build tools), only if missing;
#  2. MuJoCo 3.17.0's shared library and headers from the PyPI wheel `mujoco==3.17.0`
#     into third_party/mujoco-3.17.0/{lib,include} (ignored by git), found by mujoco-rs
#     through MUJOCO_DYNAMIC_LINK_DIR (.cargo/config.toml);
#  3. the YCB objects' convex decompositions (scripts/setup_ycb.sh, into third_party/ycb).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
MJ_VERSION=3.17.0
MJ_DIR="$ROOT/third_party/mujoco-$MJ_VERSION"

# --- 1. Debian packages -------------------------------------------------------------------
PKGS=(coinor-libipopt-dev cmake libclang-dev pkg-config fonts-dejavu-core)
# pip fetches the MuJoCo wheel; Debian's python3-pip when no pip is available.
if [ ! -f "$MJ_DIR/lib/libmujoco.so.$MJ_VERSION" ] && ! python3 -m pip --version >/dev/null 2>&1; then
    PKGS+=(python3 python3-pip)
fi
missing=()
for p in "${PKGS[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing Debian packages: ${missing[*]}"
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then
        if command -v sudo >/dev/null 2>&1; then
            SUDO="sudo"
        else
            echo "setup: missing Debian packages ${missing[*]} and no root or sudo to install them" >&2
            exit 1
        fi
    fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
fi

# --- 2. MuJoCo from the PyPI wheel --------------------------------------------------------
if [ -f "$MJ_DIR/lib/libmujoco.so.$MJ_VERSION" ] && [ -L "$MJ_DIR/lib/libmujoco.so" ] \
    && [ -f "$MJ_DIR/include/mujoco/mujoco.h" ]; then
    :
else
    echo "setup: fetching MuJoCo $MJ_VERSION from PyPI (wheel mujoco==$MJ_VERSION)"
    PY="$(command -v python3 || true)"
    if [ -z "$PY" ]; then echo "setup: python3 with pip is required to fetch the wheel" >&2; exit 1; fi
    TMP="$(mktemp -d)"
    trap 'rm -rf "$TMP"' EXIT
    "$PY" -m pip download "mujoco==$MJ_VERSION" --no-deps --only-binary=:all: \
        --platform manylinux_2_28_x86_64 --python-version 3.11 -d "$TMP" -q
    WHEEL="$(ls "$TMP"/mujoco-"$MJ_VERSION"-*.whl | head -n1)"
    # A wheel is a zip; unpack with Python so that no `unzip` is needed.
    "$PY" - "$WHEEL" "$TMP/unpacked" <<'PYEOF'
import sys, zipfile
wheel, out = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(wheel) as z:
    names = [n for n in z.namelist()
             if n.startswith("mujoco/include/") or n.startswith("mujoco/libmujoco.so")]
    z.extractall(out, members=names)
PYEOF
    rm -rf "$MJ_DIR.partial"
    mkdir -p "$MJ_DIR.partial/lib"
    cp "$TMP/unpacked/mujoco/libmujoco.so.$MJ_VERSION" "$MJ_DIR.partial/lib/"
    cp -r "$TMP/unpacked/mujoco/include" "$MJ_DIR.partial/include"
    ln -sf "libmujoco.so.$MJ_VERSION" "$MJ_DIR.partial/lib/libmujoco.so"
    rm -rf "$MJ_DIR"
    mv "$MJ_DIR.partial" "$MJ_DIR"
    echo "setup: MuJoCo installed in $MJ_DIR"
fi

# --- 3. YCB objects -----------------------------------------------------------------------
bash "$ROOT/scripts/setup_ycb.sh"
