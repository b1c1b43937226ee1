"""The extension loads MuJoCo 3.17.0 from the installed `mujoco` wheel (rpath $ORIGIN/../mujoco), so an install
needs nothing from the clone at run time."""

import importlib.util
import os
import pathlib

import pytest

import edirl


def test_libmujoco_comes_from_the_installed_mujoco_package():
    maps = pathlib.Path("/proc/self/maps")
    if not maps.exists():
        pytest.skip("needs /proc/self/maps (Linux)")
    edirl.TaskEnv("hopper")  # the library is loaded with the extension; this also runs it
    loaded = {line.split()[-1] for line in maps.read_text().splitlines() if "libmujoco.so" in line}
    spec = importlib.util.find_spec("mujoco")
    assert spec is not None and spec.submodule_search_locations
    wheel_dir = os.path.realpath(list(spec.submodule_search_locations)[0])
    assert loaded == {os.path.join(wheel_dir, "libmujoco.so.3.17.0")}, loaded
