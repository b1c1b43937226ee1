#!/usr/bin/env bash
# Measures the Ray executor (docs/benchmarks.md, "Units on Ray"): per-unit overhead with no-op units, and the
# speed-up of two CPU-bound units on a local Ray instance with 2 CPUs against 1.
# Usage: bash scripts/bench-ray.sh [BIN] [PYTHON]  (defaults: target/release/edirl, target/ray-venv/bin/python;
# build with `cargo build --release -p edirl-cli --features mujoco`, install ray with scripts/test-ray.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
bin=$(realpath "${1:-target/release/edirl}")
p="${2:-target/ray-venv/bin/python}"
# Absolute, but not resolved: a venv's python is a symlink to the base interpreter, which has no ray.
py="$(cd "$(dirname "$p")" && pwd)/$(basename "$p")"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs); load: $(cut -d' ' -f1-3 /proc/loadavg)"

# 1. Overhead: the 60 units of a tiny maze run, all done, run again as Ray tasks (each `edirl units run DIR ID`
#    answers "already done": a no-op unit) on a 1-CPU local instance, against the same commands one after the
#    other without Ray.
"$bin" --quiet continuous --task maze --profile tiny --methods airl --seeds 1 --out tiny
"$py" - "$root/python/edirl/ray_exec.py" "$bin" "$work/tiny" <<'PY'
import importlib.util, json, subprocess, sys, time
spec = importlib.util.spec_from_file_location("ray_exec", sys.argv[1]); m = importlib.util.module_from_spec(spec)
spec.loader.exec_module(m)
binary, out = sys.argv[2], sys.argv[3]
ids = [json.loads(l)["id"] for l in open(f"{out}/units/plan.jsonl")]
t = time.perf_counter()
for i in ids:
    subprocess.run([binary, "--quiet", "units", "run", out, i], check=True, stdout=subprocess.DEVNULL)
plain = (time.perf_counter() - t) / len(ids)
import ray
t = time.perf_counter(); m._start_ray(ray, "local", 1); init = time.perf_counter() - t
for rep in range(2):
    t = time.perf_counter()
    res = list(m._run_batch(ray, [{"id": i, "deps": []} for i in ids], binary, out, 3))
    per = (time.perf_counter() - t) / len(ids)
    assert len(res) == len(ids) and all(r["ok"] for r in res)
    print(f"no-op unit: {1000 * plain:.1f} ms as a plain process, {1000 * per:.1f} ms as a Ray task "
          f"(1 CPU, {len(ids)} units, pass {rep + 1}); Ray's share {1000 * (per - plain):.1f} ms; ray.init {init:.1f} s")
open("init.txt", "w").write(f"{init:.2f}")
ray.shutdown()
PY
init=$(cat init.txt)

# 2. Speed-up: a plan with two independent CPU-bound units (the experts of a 1-design demo set and a 1-design
#    test set, 400k PPO steps each); they are removed and rerun, with 1 and 2 Ray CPUs (and locally).
python3 - "$root/mujoco/assets/env-sets/maze" <<'PY'
import json, sys
d = json.load(open(f"{sys.argv[1]}/demo.json")); t = json.load(open(f"{sys.argv[1]}/test.json"))
json.dump({"0": d["0"]}, open("demo1.json", "w")); k = next(iter(t)); json.dump({k: t[k]}, open("test1.json", "w"))
json.dump({"expert_ppo": {"total_timesteps": 400000}}, open("cfg.json", "w"))
PY
"$bin" --quiet continuous --task maze --profile tiny --methods airl --seeds 1 --demo-set demo1.json \
    --test-set test1.json --config cfg.json --out two --jobs 2
experts=$(grep ',expert,' two/units.csv | cut -d, -f1)
run() {
    for id in $experts; do rm -rf "two/units/units/$id"; done
    local t0 t1
    t0=$(date +%s.%N)
    "$bin" --quiet units run two "$@" > /dev/null
    t1=$(date +%s.%N)
    echo "$(echo "$t1 - $t0" | bc)"
}
for rep in 1 2; do
    l1=$(run --jobs 1); l2=$(run --jobs 2)
    r1=$(run --executor ray --address local --jobs 1 --ray-python "$py")
    r2=$(run --executor ray --address local --jobs 2 --ray-python "$py")
    secs=$(for id in $experts; do grep -o '"seconds": [0-9.]*' "two/units/units/$id/done.json" | cut -d' ' -f2; done \
        | paste -sd' ')
    echo "two 400k-step experts, pass $rep: local 1 job ${l1} s, 2 jobs ${l2} s; ray 1 CPU ${r1} s, 2 CPUs ${r2} s" \
        "(whole commands, each starting Ray); ray speed-up $(echo "scale=2; $r1 / $r2" | bc)x, net of ray.init's" \
        "$init s $(echo "scale=2; ($r1 - $init) / ($r2 - $init)" | bc)x; last unit-seconds $secs;" \
        "load $(cut -d' ' -f1-3 /proc/loadavg)"
done

# 3. The same speed-up on a running instance, as a cluster user sees it: `ray start --head` once (1 CPU, then 2),
#    each command connecting with --address instead of starting and stopping its own instance.
ray_cli="$(dirname "$py")/ray"
port=6391
for rep in 1 2; do
    for cpus in 1 2; do
        "$ray_cli" start --head --num-cpus "$cpus" --node-ip-address 127.0.0.1 --port "$port" \
            --include-dashboard false --disable-usage-stats > /dev/null 2>&1
        t=$(run --executor ray --address "127.0.0.1:$port" --ray-python "$py")
        "$ray_cli" stop --force > /dev/null 2>&1
        if [ "$cpus" = 1 ]; then c1=$t; else c2=$t; fi
    done
    secs=$(for id in $experts; do grep -o '"seconds": [0-9.]*' "two/units/units/$id/done.json" | cut -d' ' -f2; done \
        | paste -sd' ')
    echo "two 400k-step experts on a running instance, pass $rep: 1 CPU ${c1} s, 2 CPUs ${c2} s; speed-up" \
        "$(echo "scale=2; $c1 / $c2" | bc)x; last unit-seconds $secs; load $(cut -d' ' -f1-3 /proc/loadavg)"
done
