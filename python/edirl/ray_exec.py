"""Run edirl's units of work (the ED-AIRL experiment's experts, AIRL runs, inner policies and evaluations) as Ray
tasks, one CPU each.

A unit is a JSON spec in the store's plan (``OUT/units/plan.jsonl``) with a deterministic seed; running it means
``edirl units run OUT ID`` on any machine that reaches the output folder ``OUT`` (a shared filesystem or object
storage mounted at the same path on every worker) and has the ``edirl`` binary at the same path. A unit is done
when ``OUT/units/ID/done.json`` is there and every output it lists has its recorded SHA-256: done units are never
rerun, and a half-written unit (a worker lost mid-run) is not done, so it is cleaned and rerun.

Two ways in, both pure Python (no compiled extension needed; workers need only ``ray``):

* :func:`run_units` from Python: ``run_units("OUT")`` runs every unit of the plan that is not done;
* ``edirl continuous ... --executor ray`` and ``edirl units run OUT --executor ray``: the ``edirl`` binary starts
  this file as its Ray driver (``python -c``) and talks to it in JSON lines (see :func:`main`).

``ray`` is imported only when units are run, never when this module is imported.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import socket
import queue
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence

__all__ = ["run_units", "is_done", "main"]

#: Attempts after the first when a unit's process or its Ray worker is lost (killed, node gone).
DEFAULT_MAX_RETRIES = 3


def _one_line(text: str) -> str:
    """The last non-empty line of ``text`` (tracebacks end with the exception), trimmed."""
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[-1] if lines else ""


def _unit_task(binary: str, out_dir: str, unit_id: str, threads: int, *deps: Dict[str, Any]) -> Dict[str, Any]:
    """One unit, in a Ray worker. ``deps`` are the results of the units it takes inputs from: Ray passes them only
    once they are finished, so this runs after its inputs, and returns "blocked" without running if one failed."""
    for d in deps:
        if not d.get("ok"):
            return {"id": unit_id, "ok": False, "blocked_by": d.get("blocked_by") or d["id"]}
    env = dict(os.environ)
    # One Ray CPU, one thread: the unit's own rayon pool must not take the node's other CPUs.
    env["RAYON_NUM_THREADS"] = str(threads)
    host = socket.gethostname()
    start = time.monotonic()
    try:
        proc = subprocess.run(
            [binary, "--quiet", "units", "run", out_dir, unit_id],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
    except OSError as e:
        return {
            "id": unit_id,
            "ok": False,
            "error": f"cannot run {binary} on worker {host} ({e.strerror}): install edirl at that path on every worker",
        }
    if proc.returncode < 0:
        # Killed by a signal (OOM killer, preemption): the unit is lost, not failed. Raising makes Ray retry it
        # (retry_exceptions); the next attempt finds the half-written folder not done and reruns the unit.
        raise RuntimeError(f"unit {unit_id}: the edirl process was killed by signal {-proc.returncode} on {host}")
    ok = proc.returncode == 0
    error = None if ok else (_one_line(proc.stderr) or f"edirl exited with code {proc.returncode}")
    return {"id": unit_id, "ok": ok, "error": error, "host": host, "seconds": time.monotonic() - start}


def _start_ray(ray: Any, address: Optional[str], num_cpus: Optional[int]) -> bool:
    """Connects to ``address`` or starts a local instance (``local``: loopback only, no dashboard); returns whether
    this call started Ray (and so should stop it). An already initialised Ray is used as it is."""
    if ray.is_initialized():
        return False
    if address in (None, "", "local"):
        ray.init(
            num_cpus=num_cpus,
            include_dashboard=False,
            log_to_driver=False,
            _node_ip_address="127.0.0.1",
        )
    else:
        if num_cpus is not None:
            raise ValueError("num_cpus: only for a local instance (address 'local'); a cluster has its own CPUs")
        ray.init(address=address, log_to_driver=False)
    return True


def _run_batch(
    ray: Any,
    jobs: Sequence[Dict[str, Any]],
    binary: str,
    out_dir: str,
    max_retries: int,
    cancelled: Callable[[], bool] = lambda: False,
) -> Iterator[Dict[str, Any]]:
    """Submits every job at once, each after the jobs it depends on (Ray holds a task until its arguments, the
    dependencies' results, are ready), and yields one result per unit that ran, as they finish. Units blocked by
    a failed dependency yield nothing.

    Once ``cancelled()`` is true (checked every 0.2 s), or on ``KeyboardInterrupt``, the unfinished tasks are
    cancelled: a running one gets ``KeyboardInterrupt``, which kills its ``edirl`` process (so the unit leaves
    no record and runs again next time), a waiting one never starts; they yield nothing. The units that finish
    meanwhile are still yielded."""
    module = sys.modules.get(__name__)
    if __name__ != "__main__" and module is not None:
        # Ship this module's code with the task: workers need ray, not this package. (`__main__` and modules
        # loaded outside sys.modules are shipped by value anyway.)
        ray.cloudpickle.register_pickle_by_value(module)
    task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(_unit_task)
    refs: Dict[str, Any] = {}
    deps_of: Dict[str, List[str]] = {}
    for job in jobs:
        uid = job["id"]
        deps_of[uid] = [d for d in job.get("deps", []) if d in refs]
        refs[uid] = task.remote(binary, out_dir, uid, 1, *[refs[d] for d in deps_of[uid]])
    pending = {ref: uid for uid, ref in refs.items()}
    state: Dict[str, bool] = {}

    def succeeded(uid: str) -> bool:
        if uid not in state:
            try:
                state[uid] = bool(ray.get(refs[uid]).get("ok"))
            except Exception:
                state[uid] = False
        return state[uid]

    stopping = False

    def cancel_pending() -> None:
        for ref in pending:
            try:
                ray.cancel(ref)
            except Exception:  # already finished, or its worker is gone
                pass

    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
            if not stopping and cancelled():
                stopping = True
                cancel_pending()
            for ref in ready:
                uid = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as e:  # the task raised (retries exhausted), or a dependency's error reached it
                    state[uid] = False
                    if stopping or any(not succeeded(d) for d in deps_of[uid]):
                        continue
                    yield {"id": uid, "ok": False, "error": _one_line(e) or type(e).__name__}
                    continue
                state[uid] = bool(res.get("ok"))
                if "blocked_by" in res:
                    continue
                yield res
    except KeyboardInterrupt:
        cancel_pending()
        raise


def _store_units(out_dir: str) -> str:
    units = os.path.join(out_dir, "units")
    if not os.path.isfile(os.path.join(units, "plan.jsonl")):
        raise ValueError(f"store_dir: {out_dir}: no units here (expected the output folder of `edirl continuous`)")
    return units


def _read_plan(units: str) -> List[Dict[str, Any]]:
    """The plan's lines ``{"id", "spec"}``, first occurrence of an id only (as the Rust store reads it)."""
    out, seen = [], set()
    path = os.path.join(units, "plan.jsonl")
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
                uid = entry["id"]
                spec = entry["spec"]
            except (ValueError, KeyError, TypeError) as e:
                raise ValueError(f"{path}:{n}: {e}") from None
            if uid not in seen:
                seen.add(uid)
                out.append({"id": uid, "spec": spec})
    return out


def _input_units(spec: Dict[str, Any]) -> List[str]:
    """The unit ids a spec's inputs name (``{"unit": ID, "file": ...}``; file inputs name none)."""
    deps = []
    for ref in (spec.get("inputs") or {}).values():
        if isinstance(ref, dict) and "unit" in ref and ref["unit"] not in deps:
            deps.append(ref["unit"])
    return deps


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def is_done(store: str, uid: str) -> bool:
    """Whether unit ``uid`` of the store ``store`` (``OUT/units``, holding ``plan.jsonl``) is done: its
    ``done.json`` parses, names the unit with status ``ok``, and every output it lists has its recorded SHA-256
    (the Rust store's check)."""
    folder = os.path.join(store, "units", uid)
    try:
        with open(os.path.join(folder, "done.json"), encoding="utf-8") as f:
            record = json.load(f)
        if record.get("id") != uid or record.get("status") != "ok":
            return False
        return all(_sha256(os.path.join(folder, name)) == want for name, want in record.get("outputs", {}).items())
    except (OSError, ValueError, AttributeError):
        return False


def run_units(
    store_dir: "str | os.PathLike[str]",
    ids: Optional[Sequence[str]] = None,
    address: Optional[str] = None,
    binary: Optional["str | os.PathLike[str]"] = None,
    *,
    num_cpus: Optional[int] = None,
    max_retries: int = DEFAULT_MAX_RETRIES,
    check: bool = True,
    on_finished: Optional[Callable[[Dict[str, Any]], None]] = None,
) -> Dict[str, Any]:
    """Runs the units of an ``edirl continuous`` output folder that are not done, as Ray tasks of one CPU each.

    ``store_dir``: the output folder (holding ``world.json`` and ``units/``), reachable at this path from every
    worker. ``ids``: run only these units and the units they depend on (default: the whole plan). ``address``:
    a Ray cluster (``ray://host:10001``, ``host:6379`` or ``auto``), or ``local`` (default, unless ``RAY_ADDRESS``
    is set) for a local instance on loopback with ``num_cpus`` CPUs (default: all); an already initialised Ray is
    used as it is. ``binary``: the ``edirl`` CLI (built with MuJoCo), installed at this path on every worker
    (default: ``$EDIRL_BIN``, else ``edirl`` on ``PATH``). ``max_retries``: attempts after the first when a unit's
    process or worker is lost. ``on_finished`` is called with each unit's result as it finishes.

    Returns ``{"ran", "already_done", "failed", "blocked", "units"}``: counts, and per unit of the plan
    ``{"id", "kind", "outcome", "error"}`` with outcome ``done``, ``already done``, ``failed``, ``blocked`` or
    ``not requested``. With ``check`` (default), a failed or blocked unit raises ``RuntimeError`` naming the first
    failed unit. Bad arguments raise ``ValueError`` naming the argument.
    """
    out_dir = os.path.abspath(os.fspath(store_dir))
    units = _store_units(out_dir)
    if binary is None:
        binary = os.environ.get("EDIRL_BIN") or shutil.which("edirl")
        if binary is None:
            raise ValueError("binary: no edirl on PATH and EDIRL_BIN is not set; pass binary=PATH")
    binary = os.path.abspath(os.fspath(binary))
    if not os.access(binary, os.X_OK):
        raise ValueError(f"binary: {binary} is not an executable file")
    if not isinstance(max_retries, int) or max_retries < 0:
        raise ValueError(f"max_retries: {max_retries!r}; it must be an integer >= 0")
    if num_cpus is not None and (not isinstance(num_cpus, int) or num_cpus < 1):
        raise ValueError(f"num_cpus: {num_cpus!r}; it must be an integer >= 1")
    if address is None:
        address = os.environ.get("RAY_ADDRESS") or "local"

    plan = _read_plan(units)
    index = {e["id"]: i for i, e in enumerate(plan)}
    deps = [[index[d] for d in _input_units(e["spec"]) if d in index] for e in plan]
    needed = [ids is None] * len(plan)
    if ids is not None:
        stack = []
        for uid in ids:
            if uid not in index:
                raise ValueError(f"ids: unit {uid} is not in the plan")
            stack.append(index[uid])
        while stack:
            i = stack.pop()
            if not needed[i]:
                needed[i] = True
                stack.extend(deps[i])
    done = [is_done(units, e["id"]) for e in plan]
    outcome: List[Dict[str, Any]] = []
    for i, e in enumerate(plan):
        state = "already done" if done[i] else (None if needed[i] else "not requested")
        outcome.append({"id": e["id"], "kind": e["spec"].get("kind"), "outcome": state, "error": None})
    # Plan order is dependency order (the store only adds a unit after its inputs).
    jobs = [
        {"id": e["id"], "deps": [plan[d]["id"] for d in deps[i] if not done[d]]}
        for i, e in enumerate(plan)
        if outcome[i]["outcome"] is None
    ]

    if jobs:
        try:
            import ray
        except ImportError:
            raise ValueError(f"ray is not installed in {sys.executable}: pip install ray") from None
        started = _start_ray(ray, address, num_cpus)
        try:
            for res in _run_batch(ray, jobs, binary, out_dir, max_retries):
                i = index[res["id"]]
                if res.get("ok") and not is_done(units, res["id"]):
                    res = dict(res, ok=False, error=f"the worker succeeded, but {os.path.join(units, 'units', res['id'])} "
                               "holds no done unit (is the folder shared with the workers?)")
                outcome[i]["outcome"] = "done" if res.get("ok") else "failed"
                outcome[i]["error"] = res.get("error")
                if on_finished is not None:
                    on_finished(dict(outcome[i]))
        finally:
            if started:
                ray.shutdown()
        # Anything still open sits downstream of a failure.
        for i in range(len(plan)):
            if outcome[i]["outcome"] is None:
                outcome[i]["outcome"] = "blocked"

    count = lambda what: sum(1 for u in outcome if u["outcome"] == what)  # noqa: E731
    summary = {
        "ran": count("done"),
        "already_done": count("already done"),
        "failed": count("failed"),
        "blocked": count("blocked"),
        "units": outcome,
    }
    if check:
        first = next((u for u in outcome if u["outcome"] == "failed"), None)
        first = first or next((u for u in outcome if u["outcome"] == "blocked"), None)
        if first is not None:
            why = f"failed: {first['error']}" if first["outcome"] == "failed" else "blocked by a failed unit"
            raise RuntimeError(f"unit {first['id']} ({first['kind']}): {why}")
    return summary


def main(argv: Optional[Sequence[str]] = None) -> int:
    """The Ray driver of the ``edirl`` binary (``--executor ray``), speaking JSON lines.

    It connects to ``--address`` (or starts a local instance for ``local``, with ``--num-cpus`` CPUs) and writes
    ``{"event": "ready", "cpus": N}`` (or ``{"event": "error", "message": ...}`` and exits 3). Then, per line
    ``{"jobs": [{"id", "kind", "deps"}, ...]}`` on stdin (dependency order), it submits one Ray task per unit,
    each running ``BINARY units run DIR ID``, and writes ``{"event": "finished", "id", "ok", "error"}`` per unit
    that ran and ``{"event": "batch_done"}`` at the end of the batch. A line ``{"cancel": true}`` during a batch
    cancels its unfinished units (see :func:`_run_batch`); the batch then ends as usual. EOF on stdin stops it
    (and a local instance), cancelling a batch in progress.
    """
    p = argparse.ArgumentParser(prog="python -m edirl.ray_exec", description=main.__doc__)
    p.add_argument("--address", default="local")
    p.add_argument("--binary", required=True)
    p.add_argument("--dir", required=True, help="the output folder (world.json, units/)")
    p.add_argument("--num-cpus", type=int, default=None)
    p.add_argument("--max-retries", type=int, default=DEFAULT_MAX_RETRIES)
    args = p.parse_args(argv)

    # The protocol owns the real stdout; anything else that prints there (Ray, the daemons it starts) goes to
    # stderr, so the lines the binary reads are only ours.
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr

    def say(**msg: Any) -> None:
        proto.write(json.dumps(msg) + "\n")
        proto.flush()

    try:
        import ray
    except ImportError:
        say(event="error", message=f"ray is not installed in {sys.executable}: pip install ray")
        return 3
    try:
        started = _start_ray(ray, args.address, args.num_cpus)
    except Exception as e:  # connection refused, bad address, ...
        say(event="error", message=f"--address {args.address}: cannot start or reach Ray: {_one_line(e)}")
        return 3
    # stdin is read on its own thread, so a cancel request reaches a batch in progress.
    batches: "queue.Queue[Optional[str]]" = queue.Queue()
    cancel = threading.Event()

    def read_stdin() -> None:
        for line in sys.stdin:
            if not line.strip():
                continue
            try:
                is_cancel = bool(json.loads(line).get("cancel"))
            except (ValueError, AttributeError):
                is_cancel = False  # the batch loop reports the bad line
            if is_cancel:
                cancel.set()
            else:
                batches.put(line)
        cancel.set()
        batches.put(None)

    threading.Thread(target=read_stdin, daemon=True).start()
    try:
        say(event="ready", cpus=ray.cluster_resources().get("CPU"))
        while True:
            line = batches.get()
            if line is None:
                break
            cancel.clear()
            jobs = json.loads(line)["jobs"]
            out_dir = os.path.abspath(args.dir)
            for res in _run_batch(ray, jobs, args.binary, out_dir, args.max_retries, cancel.is_set):
                say(event="finished", id=res["id"], ok=bool(res.get("ok")), error=res.get("error"))
            say(event="batch_done")
    except Exception as e:
        say(event="error", message=f"the Ray driver failed: {_one_line(e) or type(e).__name__}")
        return 3
    finally:
        if started:
            ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
