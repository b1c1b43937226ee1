#!/usr/bin/env bash
# Stable-Baselines3 on edirl's gymnasium environments (python/tests/test_sb3.py): a venv under target/sb3-venv with
# stable-baselines3 from PyPI (it pulls torch and its CUDA wheels: about 5.4 GB installed, 2-3 minutes to fetch)
# and the package (`pip install ./python`, which reuses cargo's build cache of scripts/test-python.sh).
# Idempotent: a re-run reuses the venv.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
venv="$root/target/sb3-venv"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "stable-baselines3>=2.4" pytest "gymnasium>=1.0,<2"
"$venv/bin/python" -m pip install --quiet ./python
EDIRL_SB3_REQUIRED=1 exec "$venv/bin/python" -m pytest -q python/tests/test_sb3.py "$@"
