#!/usr/bin/env bash
# Measures two CPU-bound units (400k-step experts of a 1-design demo set and a 1-design test set, as in
# scripts/bench-ray.sh part 2) as plain `edirl units run DIR ID` processes: alone one after the other and side by
# side, with RAYON_NUM_THREADS=1 and 2, and through the local executor (docs/benchmarks.md, "Why a unit alone was
# slow"). Usage: bash scripts/bench-handoff.sh [BIN]  (default target/release/edirl, built with --features mujoco).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
B=$(realpath "${1:-target/release/edirl}")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
python3 - "$root/mujoco/assets/env-sets/maze" <<'PY'
import json, sys
d = json.load(open(f"{sys.argv[1]}/demo.json")); t = json.load(open(f"{sys.argv[1]}/test.json"))
json.dump({"0": d["0"]}, open("demo1.json", "w")); k = next(iter(t)); json.dump({k: t[k]}, open("test1.json", "w"))
json.dump({"expert_ppo": {"total_timesteps": 400000}}, open("cfg.json", "w"))
PY
"$B" --quiet continuous --task maze --profile tiny --methods airl --seeds 1 --demo-set demo1.json \
    --test-set test1.json --config cfg.json --out two --jobs 2 > /dev/null
set -- $(grep ',expert,' two/units.csv | cut -d, -f1); a=$1; b=$2
rmu() { rm -rf "two/units/units/$a" "two/units/units/$b"; }
t() { date +%s.%N; }
for rep in 1 2; do
  for th in 1 2; do
    rmu; t0=$(t); RAYON_NUM_THREADS=$th "$B" --quiet units run two "$a" > /dev/null; t1=$(t)
    RAYON_NUM_THREADS=$th "$B" --quiet units run two "$b" > /dev/null; t2=$(t)
    rmu; t3=$(t); RAYON_NUM_THREADS=$th "$B" --quiet units run two "$a" > /dev/null &
    RAYON_NUM_THREADS=$th "$B" --quiet units run two "$b" > /dev/null; wait; t4=$(t)
    rmu; t5=$(t); RAYON_NUM_THREADS=$th "$B" --quiet units run two --jobs 1 > /dev/null; t6=$(t)
    rmu; t7=$(t); RAYON_NUM_THREADS=$th "$B" --quiet units run two --jobs 2 > /dev/null; t8=$(t)
    python3 -c "
a,b,c,d,e,f,g,h,i=[float(x) for x in '$t0 $t1 $t2 $t3 $t4 $t5 $t6 $t7 $t8'.split()]
print(f'pass $rep, RAYON_NUM_THREADS=$th: alone {b-a:.2f} + {c-b:.2f} = {c-a:.2f} s; side by side {e-d:.2f} s ({(c-a)/(e-d):.2f}x); executor --jobs 1 {g-f:.2f} s, --jobs 2 {i-h:.2f} s')"
  done
done
