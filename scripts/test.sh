#!/usr/bin/env bash
# The project's test command (the README's): the tabular and learning crates, then the MuJoCo crate, whose
# library the setup step fetches first (nothing needs installing by hand), then `edirl expert` and the
# adversarial-IRL and continuous-experiment commands (the main binary built with its `mujoco` feature), then the
# Python package (a venv under target/py-venv; maturin, numpy, gymnasium, mujoco and pytest from PyPI), then the
# Ray executor on a local Ray instance (ray from PyPI into target/ray-venv), then Stable-Baselines3 on the gymnasium
# environments (stable-baselines3 and torch from PyPI into target/sb3-venv, ~5.8 GB).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace
bash scripts/setup-mujoco.sh
(cd mujoco && cargo test)
cargo test -p edirl-cli --features mujoco --test expert --test airl --test continuous --test rime
# The Python tests drive the `edirl` binary that the cargo tests above built with the `mujoco` feature.
EDIRL_BIN="$(cd "${CARGO_TARGET_DIR:-target}" && pwd)/debug/edirl" bash scripts/test-python.sh
bash scripts/test-ray.sh
bash scripts/test-sb3.sh
