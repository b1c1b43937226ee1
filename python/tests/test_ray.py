"""edirl.ray_exec: the units of an `edirl continuous` output folder as Ray tasks.

The checks of arguments and of the store need neither Ray nor the binary and always run. The runs need a Python
with ray and the edirl CLI (``EDIRL_BIN``): ``scripts/test-ray.sh`` provides both and sets ``EDIRL_RAY_REQUIRED=1``,
which turns a missing one into a failure instead of a skip.
"""

import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
SOURCE = HERE.parent / "edirl" / "ray_exec.py"


def _load():
    """The installed module if there is one, else the source file (it needs no compiled extension)."""
    try:
        from edirl import ray_exec

        return ray_exec
    except ImportError:
        spec = importlib.util.spec_from_file_location("edirl_ray_exec", SOURCE)
        module = importlib.util.module_from_spec(spec)
        sys.modules["edirl_ray_exec"] = module
        spec.loader.exec_module(module)
        return module


ray_exec = _load()


def _fake_store(root: Path, done=("a", "b")):
    """A store of three units a, b, c(a, b) with ids made of one letter; the units in ``done`` are done."""
    units = root / "units"
    (units / "units").mkdir(parents=True)
    ids = {n: n * 32 for n in "abc"}
    lines = []
    for n in "abc":
        inputs = {} if n != "c" else {"x": {"unit": ids["a"], "file": "out.json"}, "y": {"unit": ids["b"], "file": "out.json"}}
        lines.append(json.dumps({"id": ids[n], "spec": {"kind": "toy", "seed": 0, "params": {}, "inputs": inputs}}))
    (units / "plan.jsonl").write_text("\n".join(lines) + "\n")
    for n in done:
        d = units / "units" / ids[n]
        d.mkdir()
        (d / "out.json").write_text(n)
        sha = hashlib.sha256(n.encode()).hexdigest()
        record = {"id": ids[n], "kind": "toy", "status": "ok", "seconds": 0.1, "outputs": {"out.json": sha}}
        (d / "done.json").write_text(json.dumps(record))
    return ids


def test_importing_the_module_does_not_import_ray():
    code = f"import importlib.util, sys; s = importlib.util.spec_from_file_location('m', {str(SOURCE)!r}); " \
        "m = importlib.util.module_from_spec(s); s.loader.exec_module(m); assert 'ray' not in sys.modules; print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"


def test_done_means_done_json_and_every_output_hash(tmp_path):
    ids = _fake_store(tmp_path)
    units = str(tmp_path / "units")
    assert ray_exec.is_done(units, ids["a"]) and not ray_exec.is_done(units, ids["c"])
    (tmp_path / "units" / "units" / ids["a"] / "out.json").write_text("changed")
    assert not ray_exec.is_done(units, ids["a"])


def test_nothing_to_run_needs_no_ray(tmp_path):
    ids = _fake_store(tmp_path, done=("a", "b"))
    # Only a and b asked for: both done, c not requested; ray is never imported (nothing to run).
    s = ray_exec.run_units(tmp_path, ids=[ids["a"], ids["b"]], binary=sys.executable)
    assert (s["ran"], s["already_done"], s["failed"]) == (0, 2, 0)
    assert [u["outcome"] for u in s["units"]] == ["already done", "already done", "not requested"]


def test_bad_arguments_are_value_errors_naming_them(tmp_path):
    with pytest.raises(ValueError, match="^store_dir: .*no units here"):
        ray_exec.run_units(tmp_path, binary=sys.executable)
    ids = _fake_store(tmp_path)
    with pytest.raises(ValueError, match="^binary: .* is not an executable file"):
        ray_exec.run_units(tmp_path, binary=tmp_path / "nope")
    with pytest.raises(ValueError, match="^ids: unit z+ is not in the plan"):
        ray_exec.run_units(tmp_path, ids=["z" * 32], binary=sys.executable)
    with pytest.raises(ValueError, match="^max_retries: "):
        ray_exec.run_units(tmp_path, binary=sys.executable, max_retries=-1)
    with pytest.raises(ValueError, match="^num_cpus: "):
        ray_exec.run_units(tmp_path, binary=sys.executable, num_cpus=0)
    assert ids


def _need(what: str, ok: bool):
    if not ok:
        if os.environ.get("EDIRL_RAY_REQUIRED"):
            pytest.fail(f"{what} (EDIRL_RAY_REQUIRED is set)")
        pytest.skip(what)


@pytest.fixture(scope="module")
def binary():
    b = os.environ.get("EDIRL_BIN")
    _need("EDIRL_BIN: the edirl CLI built with --features mujoco", bool(b) and os.access(b or "", os.X_OK))
    _need("ray is not installed", importlib.util.find_spec("ray") is not None)
    return b


def _outputs(out: Path):
    units = out / "units" / "units"
    return {d.name: json.loads((d / "done.json").read_text())["outputs"] for d in units.iterdir() if not d.name.startswith(".")}


def test_run_units_on_local_ray_redoes_removed_units_as_they_were_and_reruns_nothing(tmp_path, binary):
    ref = tmp_path / "ref"
    args = ["--quiet", "continuous", "--task", "maze", "--profile", "tiny", "--methods", "airl", "--seeds", "1"]
    subprocess.run([binary, *args, "--out", str(ref)], check=True)
    work = tmp_path / "work"
    shutil.copytree(ref, work)
    kinds = {d.name: json.loads((d / "done.json").read_text())["kind"] for d in (work / "units" / "units").iterdir()}
    evals = sorted(i for i, k in kinds.items() if k == "evaluate")
    for i in evals:
        shutil.rmtree(work / "units" / "units" / i)

    seen = []
    s = ray_exec.run_units(work, ids=evals[:1], address="local", binary=binary, num_cpus=2, on_finished=seen.append)
    assert (s["ran"], s["failed"]) == (1, 0)
    assert [u["id"] for u in seen] == evals[:1]
    assert sum(u["outcome"] == "not requested" for u in s["units"]) == len(evals) - 1

    s = ray_exec.run_units(work, address="local", binary=binary, num_cpus=2)
    assert (s["ran"], s["already_done"], s["failed"], s["blocked"]) == (len(evals) - 1, len(kinds) - len(evals) + 1, 0, 0)
    # The same bytes as the local executor wrote (evaluation.json has no timings).
    assert {i: o for i, o in _outputs(work).items() if i in evals} == {i: o for i, o in _outputs(ref).items() if i in evals}
    s = ray_exec.run_units(work, address="local", binary=binary, num_cpus=2)
    assert s["ran"] == 0 and s["already_done"] == len(kinds)


def test_a_failing_unit_raises_naming_it_and_its_dependents_do_not_run(tmp_path, binary):
    out = tmp_path / "c"
    args = ["--quiet", "continuous", "--task", "maze", "--profile", "tiny", "--methods", "airl", "--seeds", "1"]
    subprocess.run([binary, *args, "--out", str(out)], check=True)
    units = out / "units" / "units"
    kinds = {d.name: json.loads((d / "done.json").read_text())["kind"] for d in units.iterdir()}
    airl = next(i for i, k in kinds.items() if k == "airl")
    evals = [i for i, k in kinds.items() if k == "evaluate"]
    for i in [airl, *evals]:
        shutil.rmtree(units / i)
    # The units' world is gone: the AIRL run fails, and the evaluations of its reward never start.
    (out / "world.json").write_text("{}")
    with pytest.raises(RuntimeError, match=f"^unit {airl} \\(airl\\): failed: .*world.json"):
        ray_exec.run_units(out, address="local", binary=binary, num_cpus=2)
    s = ray_exec.run_units(out, address="local", binary=binary, num_cpus=2, check=False)
    assert (s["ran"], s["failed"], s["blocked"]) == (0, 1, len(evals))
    assert not any((units / i).exists() for i in evals)
