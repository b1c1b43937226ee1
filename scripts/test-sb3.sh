#!/usr/bin/env bash
# Stable-Baselines3 on edirl's gymnasium environments (python/tests/test_sb3.py): a venv under target/sb3-venv with
# stable-baselines3 from PyPI (it pulls torch and its CUDA wheels: about 5.8 GB installed, 2-3 minutes to fetch)
# and the package (`pip install ./python`, which reuses cargo's build cache of scripts/test-python.sh).
# Idempotent: a re-run reuses the venv.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
venv="$root/target/sb3-venv"
python="${PYTHON:-python3}"

# torch and its CUDA wheels take ~5.8 GB installed (no CPU-only wheels on PyPI), and without a cache pip holds the
# ~3 GB of downloaded wheels until it is done: say so before pip fails halfway. Its temporary files go under
# target/ too, so that one filesystem is the one checked.
export TMPDIR="$root/target/tmp"
mkdir -p "$TMPDIR"
if ! "$venv/bin/python" -c 'import torch' >/dev/null 2>&1; then
    free_kb=$(df -Pk "$root/target" | awk 'NR==2 {print $4}')
    if [ "$free_kb" -lt 9500000 ]; then
        echo "test-sb3.sh: installing stable-baselines3 and torch into target/sb3-venv needs about 9.5 GB free; $root/target has $((free_kb / 1024)) MB" >&2
        exit 1
    fi
fi
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
# No wheel cache: it would hold a second copy of torch.
PIP_NO_CACHE_DIR=1 "$venv/bin/python" -m pip install --quiet "stable-baselines3>=2.4" pytest "gymnasium>=1.0,<2"
"$venv/bin/python" -m pip install --quiet ./python
EDIRL_SB3_REQUIRED=1 exec "$venv/bin/python" -m pytest -q python/tests/test_sb3.py "$@"
