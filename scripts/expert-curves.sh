#!/usr/bin/env bash
# Trains a PPO expert on the base design of every continuous task with `edirl expert train` and prints a
# Markdown table: budget, wall time, mean return of the last 10 training episodes (stochastic policy) and of 10
# mean-action rollouts, against the paper's expert levels (Table 4). Resumable: rerun to continue (runs are
# checkpointed after every update). Usage: bash scripts/expert-curves.sh [OUT_DIR] [TASK...]
# Budgets are overridable per task, e.g. STEPS_hopper=3000000; EDIRL=path uses an already built binary.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-target/expert-curves}"
shift || true
TASKS="${*:-maze swimmer halfcheetah hopper ant walker}"
bash scripts/setup-mujoco.sh >/dev/null
if [ -z "${EDIRL:-}" ]; then
  cargo build --release -q -p edirl-cli --features mujoco
  EDIRL="$PWD/target/release/edirl"
fi
mkdir -p "$OUT"
declare -A PAPER=([maze]=2.83 [swimmer]=174 [halfcheetah]=3728 [hopper]=2723 [ant]=2331 [walker]=-)
declare -A STEPS=([maze]=3000000 [swimmer]=2000000 [halfcheetah]=1000000 [hopper]=3000000 [ant]=3000000 [walker]=2000000)
echo "| task | env steps | wall time | last 10 training episodes | 10 mean-action rollouts | paper's expert |"
echo "|---|---|---|---|---|---|"
for t in $TASKS; do
  var="STEPS_$t"; steps="${!var:-${STEPS[$t]}}"
  dir="$OUT/$t"
  start=$(date +%s)
  "$EDIRL" --seed 0 expert train --task "$t" --design base --steps "$steps" --out "$dir" --resume 2>"$dir.log" \
    || { echo "| $t | failed: see $dir.log |"; continue; }
  secs=$(( $(date +%s) - start ))
  "$EDIRL" --seed 1000 expert rollouts --policy "$dir/policy.json" --task "$t" --design base -n 10 \
    --out "$dir/eval.jsonl" 2>>"$dir.log"
  python3 - "$dir" "$t" "$steps" "$secs" "${PAPER[$t]}" <<'PY'
import csv, json, sys
d, t, steps, secs, paper = sys.argv[1:]
rows = list(csv.DictReader(open(f"{d}/curve.csv")))
last = [float(r["episode_return"]) for r in rows[-10:]]
ev = [json.loads(l)["return"] for l in open(f"{d}/eval.jsonl")]
m1, m2 = sum(last) / len(last), sum(ev) / len(ev)
pct = "" if paper == "-" else f" ({100 * m2 / float(paper):.0f}%)"
print(f"| {t} | {int(steps):,} | {int(secs)} s | {m1:,.2f} | {m2:,.2f}{pct} | {paper} |")
PY
done
