#!/usr/bin/env python3
"""Paired comparison of `edirl continuous` methods across seeds, from one or more `report.json` files.

    python3 scripts/paired-seeds.py RUN/report.json [RUN2/report.json ...] [--against airl,dr] [--method ed] [--chosen]

For every seed that has the final-budget run of both methods, it prints the per-seed means over each set's designs
(the tables' "per run" numbers), then per set the paired differences (method - other): their mean, standard error,
how many are positive, the paired t statistic and its two-sided p-value (Student's t with n - 1 degrees of
freedom; exact by numerical integration, no SciPy needed). A later report overrides an earlier one for the same
(method, seed).

With --chosen it prints instead, for every design that the design-choosing methods (ED, DR) demonstrated in, how
many of their final runs used it and the mean score of those runs against the other runs' on each set: a design
whose demonstrations mislead (an expert that failed there, say) shows up as a large negative difference.
"""

import json
import math
import sys


def t_two_sided_p(t, df):
    """Two-sided p-value of Student's t with `df` degrees of freedom (Simpson's rule on the density)."""
    if df < 1 or not math.isfinite(t):
        return float("nan")
    c = math.gamma((df + 1) / 2) / (math.sqrt(df * math.pi) * math.gamma(df / 2))
    f = lambda x: c * (1 + x * x / df) ** (-(df + 1) / 2)  # noqa: E731
    a, n = abs(t), 20_000
    h = a / n
    inner = f(0) + f(a) + sum((4 if k % 2 else 2) * f(k * h) for k in range(1, n))
    return max(0.0, 1 - 2 * inner * h / 3)


def main(argv):
    against, method, paths, chosen = ["airl", "dr"], "ed", [], False
    it = iter(argv)
    for a in it:
        if a == "--chosen":
            chosen = True
        elif a == "--against":
            against = next(it).split(",")
        elif a == "--method":
            method = next(it)
        else:
            paths.append(a)
    if not paths:
        sys.exit(__doc__)
    runs, selections = {}, {}
    for p in paths:
        try:
            rep = json.load(open(p))
        except (OSError, ValueError) as e:
            sys.exit(f"{p}: cannot be read as a report ({e})")
        budget = rep["plan"]["profile"]["rounds"] * rep["plan"]["profile"]["per_round"]
        for r in rep["runs"]:
            if r["demos"] != budget:
                continue  # the budget figure's intermediate rounds
            means = {s: sum(x[2] for x in v) / len(v) for s, v in r["sets"].items() if v}
            runs[(r["method"], r["seed"])] = means
            sel = rep.get("selections", {}).get(f"{r['method']}/seed-{r['seed']}")
            if sel is not None and r["method"] in ("ed", "dr"):  # RIME reuses DR's designs
                selections[(r["method"], r["seed"])] = sel
            else:
                selections.pop((r["method"], r["seed"]), None)
    if chosen:
        return print_chosen(runs, selections)
    seeds = sorted({s for (_, s) in runs})
    sets = sorted({k for v in runs.values() for k in v})
    names = [method] + against
    print("| seed | " + " | ".join(f"{m} {s}" for m in names for s in sets) + " |")
    print("|---" * (1 + len(names) * len(sets)) + "|")
    for seed in seeds:
        cells = [f"{runs[(m, seed)][s]:.1f}" if (m, seed) in runs and s in runs[(m, seed)] else "" for m in names for s in sets]
        print(f"| {seed} | " + " | ".join(cells) + " |")
    print()
    print(f"| {method} minus | set | seeds | mean ± se | positive | t | p (two-sided) |")
    print("|---|---|---|---|---|---|---|")
    for other in against:
        for s in sets:
            d = [runs[(method, k)][s] - runs[(other, k)][s] for k in seeds if (method, k) in runs and (other, k) in runs]
            n = len(d)
            if n == 0:
                continue
            mean = sum(d) / n
            sd = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1)) if n > 1 else float("nan")
            se = sd / math.sqrt(n) if n > 1 else float("nan")
            t = mean / se if n > 1 and se > 0 else float("nan")
            p = t_two_sided_p(t, n - 1)
            pos = sum(x > 0 for x in d)
            print(f"| {other} | {s} | {n} | {mean:+.1f} ± {se:.1f} | {pos} of {n} | {t:.2f} | {p:.3f} |")


def design_order(design):
    """`SET:K` designs by set, then numerically by K (`demo:2` before `demo:10`)."""
    name, _, k = design.rpartition(":")
    return (name, int(k)) if k.isdigit() else (design, 0)


def print_chosen(runs, selections):
    keys = sorted(k for k in selections if k in runs)
    if not keys:
        sys.exit("no final runs with selections (ED or DR) in these reports")
    sets = sorted({s for k in keys for s in runs[k]})
    designs = sorted({d for k in keys for d in selections[k]}, key=design_order)
    mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")  # noqa: E731
    print(f"{len(keys)} runs ({', '.join(sorted({m for m, _ in keys}))})")
    print("| design | runs using it | " + " | ".join(f"{s}: with / without" for s in sets) + " |")
    print("|---" * (2 + len(sets)) + "|")
    for d in designs:
        w = [k for k in keys if d in selections[k]]
        wo = [k for k in keys if d not in selections[k]]
        cells = [f"{mean([runs[k][s] for k in w if s in runs[k]]):.1f} / {mean([runs[k][s] for k in wo if s in runs[k]]):.1f}" for s in sets]
        print(f"| {d} | {len(w)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
