#!/usr/bin/env bash
# Idempotent setup for the optional MuJoCo crate (mujoco/, outside the Cargo workspace).
#  - Fetches the MuJoCo 3.17.0 shared library from the PyPI `mujoco` wheel (pip's configured index; nothing is
#    hard-coded) into mujoco/.mujoco/lib/ (gitignored), plus a libmujoco.so symlink. mujoco-rs 7.0.0 checks at run
#    time that the library is exactly 3.17.0.
#  - Model XMLs are vendored in mujoco/assets/ (MIT, from gymnasium 1.4.0); only if one is missing is the pure-Python
#    gymnasium wheel downloaded to extract it.
# Needs only python3 with pip. Safe to run repeatedly: it does nothing when everything is present.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
MJ_VERSION=3.17.0
GYM_VERSION=1.4.0
LIB_DIR="$ROOT/mujoco/.mujoco/lib"
ASSET_DIR="$ROOT/mujoco/assets"
ASSETS="hopper half_cheetah swimmer ant walker2d walker2d_v5"
PY="${PYTHON:-python3}"
PIP_QUIET=(--quiet --disable-pip-version-check --no-input)

TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT

say() { echo "setup-mujoco: $*"; }

# pip download of one wheel. First with the running interpreter's own tags; if that finds nothing (e.g. a Python
# without a mujoco wheel), retry with an explicit manylinux_2_28 / CPython 3.12 target: only the .so inside is used,
# so the wheel's Python version does not matter.
pip_wheel() { # NAME==VERSION DEST
  if "$PY" -m pip download "${PIP_QUIET[@]}" --no-deps --only-binary=:all: "$1" -d "$2"; then return 0; fi
  say "retrying $1 with an explicit platform tag"
  "$PY" -m pip download "${PIP_QUIET[@]}" --no-deps --only-binary=:all: \
    --platform manylinux_2_28_x86_64 --python-version 3.12 --implementation cp "$1" -d "$2"
}

# --- 1. libmujoco.so.3.17.0 ---------------------------------------------------------------------------------------
if [ -f "$LIB_DIR/libmujoco.so.$MJ_VERSION" ] && [ -L "$LIB_DIR/libmujoco.so" ]; then
  say "MuJoCo $MJ_VERSION already present in ${LIB_DIR#"$ROOT"/}"
else
  case "$(uname -s)-$(uname -m)" in
    Linux-x86_64) ;;
    *) say "warning: only tested on Linux x86_64 (this is $(uname -s)-$(uname -m))" ;;
  esac
  say "downloading the mujoco==$MJ_VERSION wheel with pip"
  pip_wheel "mujoco==$MJ_VERSION" "$TMP/mj"
  WHEEL="$(ls "$TMP"/mj/mujoco-"$MJ_VERSION"-*.whl | head -n1)"
  say "extracting libmujoco.so.$MJ_VERSION from $(basename "$WHEEL")"
  "$PY" - "$WHEEL" "$TMP/so" "$MJ_VERSION" <<'PYEOF'
import sys, zipfile, os
wheel, out, ver = sys.argv[1:]
name = f"mujoco/libmujoco.so.{ver}"
with zipfile.ZipFile(wheel) as z:
    if name not in z.namelist():
        sys.exit(f"{name} not found in {wheel}")
    os.makedirs(out, exist_ok=True)
    with z.open(name) as src, open(os.path.join(out, os.path.basename(name)), "wb") as dst:
        dst.write(src.read())
PYEOF
  mkdir -p "$LIB_DIR"
  mv -f "$TMP/so/libmujoco.so.$MJ_VERSION" "$LIB_DIR/"
  ln -sfn "libmujoco.so.$MJ_VERSION" "$LIB_DIR/libmujoco.so"
  say "installed ${LIB_DIR#"$ROOT"/}/libmujoco.so.$MJ_VERSION ($(du -h "$LIB_DIR/libmujoco.so.$MJ_VERSION" | cut -f1)) and the libmujoco.so symlink"
fi

# --- 2. model XMLs (vendored; fetched only if missing) --------------------------------------------------------------
missing=""
for a in $ASSETS; do [ -f "$ASSET_DIR/$a.xml" ] || missing="$missing $a"; done
if [ -z "$missing" ]; then
  say "model XMLs present in ${ASSET_DIR#"$ROOT"/} ($ASSETS)"
else
  say "missing model XMLs:$missing; downloading the gymnasium==$GYM_VERSION wheel with pip"
  pip_wheel "gymnasium==$GYM_VERSION" "$TMP/gym"
  WHEEL="$(ls "$TMP"/gym/gymnasium-"$GYM_VERSION"-*.whl | head -n1)"
  mkdir -p "$ASSET_DIR"
  "$PY" - "$WHEEL" "$ASSET_DIR" $missing <<'PYEOF'
import sys, zipfile, os
wheel, out, names = sys.argv[1], sys.argv[2], sys.argv[3:]
with zipfile.ZipFile(wheel) as z:
    for n in names:
        data = z.read(f"gymnasium/envs/mujoco/assets/{n}.xml")
        with open(os.path.join(out, f"{n}.xml"), "wb") as f:
            f.write(data)
        print(f"setup-mujoco: extracted {n}.xml")
PYEOF
fi
say "done. Build and test with: (cd mujoco && cargo test)"
