#!/usr/bin/env python3
"""Does ED-AIRL's regret estimate point where its best guess truly fails? An experimenter's diagnostic.

For every ED run of a finished `edirl continuous` folder and every round with candidates, this compares the
designer's regret estimate of each candidate (`report.json`, `candidates`) with the *true* regret of the policy the
designer trained for its best guess in that candidate: the candidate's expert level minus that policy's mean true
return over its rollouts (the `return` of each trajectory of the policy unit), absolute or divided by the design's
expert - random range (`--normalised`). The disabled design counts as true regret 0 (no policy can move).

It reads true returns, which no learner or designer sees: it judges the designer from outside and feeds nothing
back. Output: one line per round (Spearman's rank correlation, the pick's true regret and the truly worst
candidate) and a summary: mean correlation, how often the pick was the truly worst candidate against chance, and
the pick's mean true regret against the candidates' mean.

    python3 scripts/ed-true-regret.py RUN            # RUN: the folder given to `edirl continuous --out`
    python3 scripts/ed-true-regret.py RUN --normalised
"""

import argparse
import json
import math
import os
import sys
from collections import defaultdict


def ranks(v):
    """Ranks 0..n-1 with ties averaged (for Spearman's rho)."""
    order = sorted(range(len(v)), key=lambda i: v[i])
    r = [0.0] * len(v)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and v[order[j + 1]] == v[order[i]]:
            j += 1
        for k in range(i, j + 1):
            r[order[k]] = (i + j) / 2
        i = j + 1
    return r


def spearman(x, y):
    """Spearman's rho of two equal-length lists; NaN if either is constant."""
    rx, ry = ranks(x), ranks(y)
    n = len(x)
    mx, my = sum(rx) / n, sum(ry) / n
    sxy = sum((a - mx) * (b - my) for a, b in zip(rx, ry))
    sx = math.sqrt(sum((a - mx) ** 2 for a in rx))
    sy = math.sqrt(sum((b - my) ** 2 for b in ry))
    return sxy / (sx * sy) if sx > 0 and sy > 0 else float("nan")


def policy_units(units):
    """design -> reward unit id -> the finished policy unit trained for that reward in that design."""
    out = defaultdict(dict)
    for d in sorted(os.listdir(units)):
        spec_path = os.path.join(units, d, "spec.json")
        if not os.path.exists(os.path.join(units, d, "done.json")) or not os.path.exists(spec_path):
            continue
        with open(spec_path) as f:
            s = json.load(f)
        if s.get("kind") != "policy":
            continue
        out[s["params"]["design"]][s["inputs"]["reward"]["unit"]] = d
    return out


def mean_return(units, uid):
    with open(os.path.join(units, uid, "trajectories.jsonl")) as f:
        rs = [json.loads(line)["return"] for line in f if line.strip()]
    if not rs:
        raise SystemExit(f"{units}/{uid}/trajectories.jsonl: no trajectories")
    return sum(rs) / len(rs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="the folder given to `edirl continuous --out`")
    ap.add_argument("--normalised", action="store_true", help="divide by each design's expert - random range")
    a = ap.parse_args(argv)
    rep_path = os.path.join(a.run, "report.json")
    try:
        with open(rep_path) as f:
            rep = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"{rep_path}: {e}")
    cands_by_run = rep.get("candidates") or {}
    if not cands_by_run:
        raise SystemExit(f"{rep_path}: no ED candidates (was ED run, past round 1?)")
    levels = rep["levels"]
    units = os.path.join(a.run, "units", "units")
    pol = policy_units(units)

    rhos, picked, means = [], [], []
    hits, chance = 0, 0.0
    for tag in sorted(cands_by_run):
        rounds_path = os.path.join(a.run, tag, "rounds.jsonl")
        with open(rounds_path) as f:
            rj = [json.loads(line) for line in f if line.strip()]
        # {"round": [candidate, ...]} (JSON object keys are strings)
        for rnd, cands in sorted((int(k), v) for k, v in cands_by_run[tag].items()):
            best = rj[rnd - 2]["belief"]["best"]  # the belief the round's choice was made with
            est, tru, names = [], [], []
            for c in cands:
                d = c["design"]
                if d not in levels:  # the disabled design: nothing to gain, nothing scored
                    t = 0.0
                else:
                    uid = pol.get(d, {}).get(best)
                    if uid is None:
                        raise SystemExit(f"{tag} round {rnd}: no finished policy for the best guess in {d}")
                    lv = levels[d]
                    t = lv["expert"] - mean_return(units, uid)
                    if a.normalised:
                        t /= lv["expert"] - lv["random"]
                est.append(c["regret"])
                tru.append(t)
                names.append(d)
            if len(est) < 2:
                continue
            rho = spearman(est, tru)
            ib = max(range(len(est)), key=lambda i: est[i])
            it = max(range(len(tru)), key=lambda i: tru[i])
            hits += ib == it
            chance += 1 / len(est)
            if not math.isnan(rho):
                rhos.append(rho)
            picked.append(tru[ib])
            means.append(sum(tru) / len(tru))
            print(
                f"{tag} round {rnd}: rho {rho:+.2f}; picked {names[ib]} (true regret {tru[ib]:.2f}), "
                f"truly worst {names[it]} ({tru[it]:.2f}), candidates' mean {means[-1]:.2f}"
            )
    n = len(picked)
    if n == 0:
        raise SystemExit(f"{rep_path}: no round with two or more candidates")
    kind = "normalised" if a.normalised else "absolute"
    print(
        f"{n} rounds ({kind} true regret): mean Spearman rho {sum(rhos) / max(len(rhos), 1):+.3f}; "
        f"the pick was the truly worst candidate in {hits} (chance {chance:.1f}); "
        f"true regret of the pick {sum(picked) / n:.3f} against the candidates' mean {sum(means) / n:.3f}"
    )


if __name__ == "__main__":
    sys.exit(main())
