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


def test_report_only_returns_the_report_of_what_is_done_and_runs_nothing(tmp_path):
    out = tmp_path / "run"
    args = dict(task="maze", methods="airl", seeds=1, profile="tiny", jobs=2, quiet=True)
    with pytest.raises(RuntimeError) as e:
        edirl.continuous_experiment(tmp_path / "empty", report_only=True, **args)
    assert "--report-only" in str(e.value), str(e.value)
    report = edirl.continuous_experiment(out, **args)
    same = edirl.continuous_experiment(out, report_only=True, **args)
    assert same["rows"] == report["rows"] and not same.get("stopped")
    # A run killed in its evaluations: one evaluation unit gone. The partial report is returned, not raised,
    # and the unit is not rerun.
    with open(out / "units.csv") as f:
        eval_id = next(line.split(",")[0] for line in f if line.split(",")[1:2] == ["evaluate"])
    unit = out / "units" / "units" / eval_id
    assert unit.is_dir()
    for p in sorted(unit.rglob("*"), reverse=True):
        p.rmdir() if p.is_dir() else p.unlink()
    unit.rmdir()
    partial = edirl.continuous_experiment(out, report_only=True, **args)
    assert partial["stopped"] and partial["incomplete"], partial
    assert not unit.exists(), "report_only ran a unit"
    # Without report_only the same state is run to the end, and the table is the whole one again.
    again = edirl.continuous_experiment(out, **args)
    assert again["rows"] == report["rows"]
