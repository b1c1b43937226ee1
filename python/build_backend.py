"""PEP 517 build backend of the edirl package: maturin's, after making sure that cargo can link MuJoCo.

The extension links libmujoco.so.3.17.0 (mujoco-rs 7.0.0 accepts only that version) from
``mujoco/.mujoco/lib`` of the clone (``python/.cargo/config.toml``). ``scripts/setup-mujoco.sh`` puts it there;
so that ``pip install ./python`` alone works from a clean clone, this backend does the same from the
``mujoco==3.17.0`` wheel that pip installed as a build requirement (``pyproject.toml``), before maturin runs.
At run time the extension finds the library in the installed ``mujoco`` package (an rpath, see ``build.rs``).
"""

import importlib.metadata
import importlib.util
import os
import shutil

import maturin
from maturin import (  # noqa: F401  (re-exported PEP 517 hooks)
    build_sdist,
    get_requires_for_build_editable,
    get_requires_for_build_sdist,
    get_requires_for_build_wheel,
    prepare_metadata_for_build_wheel,
)

MUJOCO_VERSION = "3.17.0"
_LIB = f"libmujoco.so.{MUJOCO_VERSION}"


def _ensure_mujoco() -> None:
    here = os.path.dirname(os.path.abspath(__file__))
    lib_dir = os.environ.get("MUJOCO_DYNAMIC_LINK_DIR") or os.path.join(here, "..", "mujoco", ".mujoco", "lib")
    if os.path.isfile(os.path.join(lib_dir, "libmujoco.so")):
        return
    hint = "or run scripts/setup-mujoco.sh first"
    try:
        version = importlib.metadata.version("mujoco")
    except importlib.metadata.PackageNotFoundError:
        raise RuntimeError(f"edirl: MuJoCo {MUJOCO_VERSION} not found: pip install mujoco=={MUJOCO_VERSION} {hint}")
    spec = importlib.util.find_spec("mujoco")
    if version != MUJOCO_VERSION or spec is None or not spec.submodule_search_locations:
        raise RuntimeError(f"edirl: needs mujoco=={MUJOCO_VERSION} to build, found {version} ({hint})")
    src = os.path.join(list(spec.submodule_search_locations)[0], _LIB)
    if not os.path.isfile(src):
        raise RuntimeError(f"edirl: {src} is missing ({hint})")
    os.makedirs(lib_dir, exist_ok=True)
    shutil.copy2(src, os.path.join(lib_dir, _LIB))
    link = os.path.join(lib_dir, "libmujoco.so")
    if os.path.lexists(link):
        os.remove(link)
    os.symlink(_LIB, link)
    print(f"edirl: copied {_LIB} from the mujoco wheel into {os.path.normpath(lib_dir)}")


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    _ensure_mujoco()
    return maturin.build_wheel(wheel_directory, config_settings, metadata_directory)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    _ensure_mujoco()
    return maturin.build_editable(wheel_directory, config_settings, metadata_directory)
