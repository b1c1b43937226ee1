#!/usr/bin/env bash
# Build and test the Python package (python/) from scratch: a venv under target/py-venv, maturin, numpy,
# gymnasium[mujoco] (gymnasium's own MuJoCo environments, which the tests compare with) and pytest from PyPI,
# `pip install ./python` (maturin compiles the extension with cargo; the package pulls mujoco==3.17.0, whose
# libmujoco the extension links and loads), then pytest.
# Idempotent: re-running reuses the venv and cargo's build cache (CARGO_TARGET_DIR, default target/ at the root,
# shared with the workspace builds), so a re-run after no change takes seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
venv="$root/target/py-venv"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "maturin>=1.7,<2" numpy pytest "gymnasium[mujoco]>=1.0,<2" "mujoco==3.17.0"
# A local folder is always rebuilt and reinstalled (cargo recompiles only what changed).
"$venv/bin/python" -m pip install --quiet ./python
# From the root, so that python/edirl (the sources, without the compiled module) does not shadow the install.
exec "$venv/bin/python" -m pytest -q python/tests "$@"
