#!/usr/bin/env bash
# The Ray executor against a real local Ray instance (two CPUs, loopback only): ray from PyPI into a venv under
# target/ray-venv (about 300 MB installed), then the ignored Ray tests of the CLI (`--executor ray`: a tiny maze
# experiment equal to the local executor's, a rerun that runs nothing, a lost worker that costs only its unit)
# and the Python module's (`edirl.ray_exec.run_units`, pure Python, needing only ray and the CLI binary).
# Idempotent: a re-run reuses the venv and cargo's build cache. Needs MuJoCo (`scripts/setup-mujoco.sh`).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
venv="$root/target/ray-venv"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "ray>=2.9" pytest
# Ray's local instance writes its logs under the temp folder and a token under ~/.ray; the tests start and stop
# their own instances (ray.shutdown() on exit), on 127.0.0.1 only.
export EDIRL_RAY_PYTHON="$venv/bin/python"
cargo test -p edirl-cli --features mujoco --test ray -- --include-ignored --test-threads=1
# The same binary the CLI tests ran (built by the command above).
bin=$(cargo test -p edirl-cli --features mujoco --test ray --no-run --message-format=json 2>/dev/null \
    | "$venv/bin/python" -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "edirl" and m.get("executable"):
        print(m["executable"])' | head -n 1)
EDIRL_BIN="$bin" EDIRL_RAY_REQUIRED=1 exec "$venv/bin/python" -m pytest -q python/tests/test_ray.py "$@"
