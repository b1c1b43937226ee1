#!/usr/bin/env python3
"""Estimates the wall time of a paper-scale ED-AIRL maze run (`edirl continuous --task maze --profile paper
--methods ed,dr,airl --seeds 5`) on N Ray workers (one CPU each), from measured unit costs and the plan's
dependency structure. Prints a Markdown table. docs/benchmarks.md ("Units on Ray") explains the inputs.

The driver (crates/edirl-airl/src/experiment.rs) runs its batches one after the other: the experts; then per
method and seed, each ED round's AIRL batch (the newest point estimate and the best guess) and its inner-policy
batch (S candidates x (1 + estimates) policies); then one batch of every evaluation (with the final best guesses
they score). A batch's units run in parallel; a batch ends when its last unit does. So the estimate is the sum over
batches of a list-scheduled makespan (longest unit first, dependencies respected) on N workers.
"""

import functools
import heapq
import random
import sys

# Seconds per environment step, per unit kind: the small-profile maze run's unit-seconds (docs/benchmarks.md,
# ED-AIRL section: expert 1,552 s for 30 x 1M steps; airl 1,229 s for 24.0M steps over 33 units; policy 1,776 s for
# 176 x 0.25M steps + 20 rollouts; evaluate 1,668 s for 261 x 0.15M steps), measured at load 3-6.
PER_STEP = {"expert": 1552 / 30e6, "airl": 1229 / 24.0e6, "policy": 1776 / (176 * 0.25e6), "evaluate": 1668 / (261 * 0.15e6)}

# The paper profile of the maze (`edirl continuous --task maze --profile paper --print-profile`).
ROUNDS, SUBSET, SEEDS = 10, 10, 5
DEMO, TEST, DISABLED = 20, 10, 1  # designs in the demo and test sets; one demo design is disabled (not evaluated)
ROLLOUT = 2 * 20_500  # AIRL / AIRL-ME steps per iteration and design (n_envs x n_steps)
COST = {
    "expert": 3_000_000 * PER_STEP["expert"],
    "estimate": 45 * ROLLOUT * PER_STEP["airl"],
    "me_per_design": 15 * ROLLOUT * PER_STEP["airl"],
    "baseline": 35 * ROLLOUT * PER_STEP["airl"],
    "policy": 2_800_000 * PER_STEP["policy"],
    "evaluate": 1_845_000 * PER_STEP["evaluate"],
}


@functools.lru_cache(maxsize=None)
def policies_per_round(trials=2000, seed=0):
    """Expected new inner policies in ED rounds 2..ROUNDS with the policy cache (crates/edirl-airl/src/ed.rs): a
    policy is one unit per (candidate design, reward), so a candidate drawn again reuses its policies for the
    point estimates it was scored with before; the best guess is new every round. Candidates: SUBSET drawn
    uniformly from the demo designs not chosen yet (the base is not in the pool); the choice among them is
    modelled as uniform (the real one is the argmax of the regret estimate, which the reuse depends on only through
    which design leaves the pool). Monte Carlo over `trials` runs with a fixed seed; returns a list of floats."""
    pool = DEMO - 1  # the demo set without the base design
    totals = [0.0] * (ROUNDS - 1)
    rnd = random.Random(seed)
    for _ in range(trials):
        remaining, estimates, seen = list(range(pool)), ["base"], set()
        for r in range(2, ROUNDS + 1):
            cands = rnd.sample(remaining, min(SUBSET, len(remaining)))
            new = len(cands)  # the best guess's policy at each candidate
            for c in cands:
                for e in estimates:
                    if (c, e) not in seen:
                        seen.add((c, e))
                        new += 1
            totals[r - 2] += new
            chosen = rnd.choice(cands)
            remaining.remove(chosen)
            estimates.append(chosen)
    return tuple(t / trials for t in totals)


def policy_counts(reuse):
    """New inner policies in ED rounds 2..ROUNDS: expected with the cache (`reuse`), else the bound S x r."""
    return [round(x) for x in policies_per_round()] if reuse else [SUBSET * r for r in range(2, ROUNDS + 1)]


def makespan(units, workers):
    """units: list of (duration, [indices of units it waits for]); greedy list scheduling, longest ready first."""
    n = len(units)
    waiting = [len(d) for _, d in units]
    dependents = [[] for _ in range(n)]
    for i, (_, deps) in enumerate(units):
        for d in deps:
            dependents[d].append(i)
    ready = [(-units[i][0], i) for i in range(n) if waiting[i] == 0]
    heapq.heapify(ready)
    running, now, free = [], 0.0, workers
    while ready or running:
        while free and ready:
            _, i = heapq.heappop(ready)
            heapq.heappush(running, (now + units[i][0], i))
            free -= 1
        now, i = heapq.heappop(running)
        free += 1
        for j in dependents[i]:
            waiting[j] -= 1
            if waiting[j] == 0:
                heapq.heappush(ready, (-units[j][0], j))
    return now


def batches(separate_seeds=False, reuse=False):
    """The driver's batches, in order: (name, units). With `separate_seeds`, one command per seed (`--seed S
    --seeds 1`, each its own output folder and experts) all at once on the cluster: their batches of a round
    overlap, modelled as one batch holding every seed's units."""
    copies = SEEDS if separate_seeds else 1
    per_round = policy_counts(reuse)
    out = [("experts", [(COST["expert"], [])] * (DEMO + TEST) * copies)]
    for _seed in range(1 if separate_seeds else SEEDS):
        for r in range(2, ROUNDS + 1):
            # Round r's designer: the newest point estimate and the best guess over the r - 1 designs so far.
            out.append(("ed airl", [(COST["estimate"], []), ((r - 1) * COST["me_per_design"], [])] * copies))
            # Without `reuse`, an upper bound: no policy reused from an earlier round.
            out.append(("ed policies", [(COST["policy"], [])] * per_round[r - 2] * copies))
    evals = []
    per_reward = DEMO - DISABLED + TEST
    finals = [ROUNDS * COST["me_per_design"]] * (2 * SEEDS) + [COST["baseline"]] * SEEDS  # ED, DR, AIRL
    for f in finals:
        evals.append((f, []))
        k = len(evals) - 1
        evals.extend([(COST["evaluate"], [k])] * per_reward)
    out.append(("evaluations", evals))
    return out


def ed_one_seed(policy_scale, workers=2, reuse=False, cost=None):
    """One ED-AIRL seed alone (`--methods ed --seeds 1`) on `workers` cores, inner policies' cost scaled by
    `policy_scale` (a warm start's share of the 2.8M steps), policies counted with the cache (`reuse`) or without;
    `cost` replaces COST's entries; returns (hours, hours without the experts)."""
    c = dict(COST, **(cost or {}))
    per_round = policy_counts(reuse)
    bs = [("experts", [(c["expert"], [])] * (DEMO + TEST))]
    for r in range(2, ROUNDS + 1):
        bs.append(("ed airl", [(c["estimate"], []), ((r - 1) * c["me_per_design"], [])]))
        bs.append(("ed policies", [(c["policy"] * policy_scale, [])] * per_round[r - 2]))
    evals = [(ROUNDS * c["me_per_design"], [])] + [(c["evaluate"], [0])] * (DEMO - DISABLED + TEST)
    bs.append(("evaluations", evals))
    t = [makespan(us, workers) for _, us in bs]
    return sum(t) / 3600, sum(t[1:]) / 3600


def main():
    if "--ed-one-seed" in sys.argv:
        per_round = policies_per_round()
        print(
            f"inner policies per ED seed: {SUBSET * sum(range(2, ROUNDS + 1))} without reuse, {sum(per_round):.0f} "
            f"expected with the cache (rounds 2-{ROUNDS}: " + ", ".join(f"{x:.0f}" for x in per_round) + ")\n"
        )
        # The partly measured paper-profile run of 2026-12-22 (1M-step warm starts; docs/benchmarks.md): mean
        # seconds of its 30 experts and 150 inner policies, at nice 19 beside other work (upper bounds).
        measured = {"expert": 326.0, "policy": 70.0 * 2.8}
        print("| inner policies | unit costs | policies | one ED seed on 2 cores | without the experts |")
        print("|---|---|---|---|---|")
        small = "small-profile per-step"
        cases = [("cold, 2.8M steps", 1.0, small, None), ("warm, 40% of the steps", 0.4, small, None)]
        cases += [("warm, 1M steps", 1 / 2.8, small, None), ("warm, 1M steps", 1 / 2.8, "2026-12-22 experts and policies", measured)]
        for label, scale, costs, cost in cases:
            for reuse in (False, True):
                t, tx = ed_one_seed(scale, reuse=reuse, cost=cost)
                count = "with the cache" if reuse else "no reuse (bound)"
                print(f"| {label} | {costs} | {count} | {t:.1f} h | {tx:.1f} h |")
        return
    print("| unit | seconds |\n|---|---|")
    for k, v in COST.items():
        print(f"| {k} | {v:.0f} |")
    for reuse in (False, True):
        bs = batches(reuse=reuse)
        total = sum(d for _, us in bs for d, _ in us)
        what = "inner policies with the cache (expected)" if reuse else "inner policies without reuse (upper bound)"
        print(f"\n{what}: {len(bs)} batches, {sum(len(us) for _, us in bs)} units, {total / 3600:.1f} unit-hours\n")
        sep = batches(separate_seeds=True, reuse=reuse)
        print("| workers | wall time | speed-up | efficiency | one command per seed, at once |\n|---|---|---|---|---|")
        one = sum(makespan(us, 1) for _, us in bs)
        for n in [1, 2, 8, 16, 32, 64, 128, 10_000]:
            t = sum(makespan(us, n) for _, us in bs)
            t_sep = sum(makespan(us, n) for _, us in sep)
            label = "unbounded" if n == 10_000 else str(n)
            eff = "" if n == 10_000 else f"{one / t / n:.0%}"
            print(f"| {label} | {t / 3600:.1f} h | {one / t:.1f}x | {eff} | {t_sep / 3600:.1f} h |")
        crit = {}
        for name, us in bs:
            crit[name] = crit.get(name, 0.0) + makespan(us, 10_000)
        print("\nunbounded workers, by batch kind: " + ", ".join(f"{k} {v / 3600:.2f} h" for k, v in crit.items()))


if __name__ == "__main__":
    main()
