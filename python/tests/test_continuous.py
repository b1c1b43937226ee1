"""The continuous experiment from Python: edirl.continuous_experiment runs what `edirl continuous` runs."""

import json
import os

import pytest

import edirl


def test_a_tiny_maze_run_returns_its_report_and_a_rerun_runs_nothing(tmp_path):
    out = tmp_path / "run"
    report = edirl.continuous_experiment(
        out, task="maze", methods="airl,bc", seeds=1, profile="tiny", jobs=2, quiet=True
    )
    with open(out / "report.json") as f:
        assert report == json.load(f)
    methods = {row["method"] for row in report["rows"]}
    assert methods == {"airl", "bc"}, report["rows"]
    for name in ("table.md", "table.csv", "units.csv"):
        assert (out / name).stat().st_size > 0
    done = sorted((p, os.stat(p).st_mtime_ns) for p in out.glob("units/units/*/done.json"))
    assert done, "units were run"
    again = edirl.continuous_experiment(
        out, task="maze", methods="airl,bc", seeds=1, profile="tiny", jobs=2, quiet=True
    )
    assert again["rows"] == report["rows"]
    assert sorted((p, os.stat(p).st_mtime_ns) for p in out.glob("units/units/*/done.json")) == done, "nothing reran"


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"methods": "ed,nope"}, "--methods"),
        ({"task": "pogo"}, "task"),
        ({"seeds": 0}, "--seeds"),
        ({"executor": "ray"}, "ray_binary"),
        ({"jobs": 0}, "--jobs"),
    ],
)
def test_bad_arguments_name_the_field(tmp_path, kwargs, field):
    args = {"task": "maze", "profile": "tiny", "seeds": 1, "quiet": True}
    args.update(kwargs)
    with pytest.raises((ValueError, RuntimeError)) as e:
        edirl.continuous_experiment(tmp_path / "x", **args)
    assert field in str(e.value), str(e.value)
    assert "\n" not in str(e.value)
