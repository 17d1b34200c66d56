#!/usr/bin/env bash
# The standalone wheel works without the clone: build it (scripts/build_wheel.sh), install it
# into a fresh virtual environment outside the clone (its dependencies, mujoco==3.17.0
# included, from PyPI), and from a folder outside the clone: check the extension names no path
# of the build machine, run an episode of a YCB object's task, plan with the native LCS-MPC,
# and ask for IPOPT (an error that says how to get it).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT="$PWD"
WHEEL="$(bash scripts/build_wheel.sh | tail -n1)"
TMP="$(mktemp -d /tmp/lcsrl-wheel.XXXXXX)"
trap 'rm -rf "$TMP"' EXIT
python3 -m venv "$TMP/venv"
"$TMP/venv/bin/python" -m pip install -q --disable-pip-version-check "$WHEEL"
SO="$(ls "$TMP"/venv/lib/python3*/site-packages/lcsrl/_lcsrl*.so)"
if readelf -d "$SO" | grep -E 'RUNPATH|RPATH' | grep -q "$ROOT"; then
    echo "test_wheel: the extension's rpath names the clone: $(readelf -d "$SO" | grep -E 'RUNPATH|RPATH')" >&2
    exit 1
fi
if readelf -d "$SO" | grep NEEDED | grep -q ipopt; then
    echo "test_wheel: the standalone extension links IPOPT" >&2
    exit 1
fi
mkdir -p "$TMP/work"
cd "$TMP/work"
env -u LCSRL_YCB_DIR "$TMP/venv/bin/python" - "$ROOT" <<'PY'
import sys
import numpy as np
import gymnasium as gym
import lcsrl

root = sys.argv[1]
assert root not in lcsrl.__file__, lcsrl.__file__
env = gym.make("lcsrl/TriFingerMug-v0")
obs, info = env.reset(seed=3)
steps = 0
done = False
while not done:
    obs, r, term, done, info = env.step(np.zeros(6, np.float32))
    assert np.isfinite(r)
    steps += 1
assert steps == env.unwrapped.task.episode_len
model = lcsrl.Lcs.random(seed=1)
mpc = lcsrl.Mpc(model, "cube")
u = mpc.act(obs["observation"] * 0, np.zeros(3))
assert np.all(np.isfinite(u))
try:
    lcsrl.Mpc(model, "cube", solver="ipopt")
except ValueError as e:
    assert "no IPOPT" in str(e) and "pip install" in str(e), e
else:
    raise AssertionError("solver='ipopt' without IPOPT did not raise")
print(f"test_wheel: ok: {steps} steps of the mug from {lcsrl.__file__}")
PY
