#!/usr/bin/env python3
"""How long a `continuous` run took and how busy its cores were, from its units' records.

Every done unit's `done.json` has `seconds` (the runner's wall time) and, since `finished_at` was kept, when it
finished (Unix seconds); older records have only `seconds`, and with `--mtime` the file's modification time stands
for the finish (right for folders made by the executor and copied with `cp -a` or hard links, wrong after a plain
copy). From these: the span from the first start to the last finish, the unit-seconds, the mean number of units in
flight (unit-seconds / span), per kind, and the gaps (stretches with no unit in flight, e.g. between invocations).
Units before `--since` (Unix seconds or an ISO date, e.g. the experts of an earlier invocation) are left out.

    python3 scripts/units-timeline.py RUN [--since 2026-12-25T11:48:40+00:00] [--mtime] [--gap 60]
"""

import argparse
import datetime as dt
import json
import os
import sys


def when(text):
    try:
        return float(text)
    except ValueError:
        return dt.datetime.fromisoformat(text).timestamp()


def records(run, use_mtime):
    """(kind, start, end, seconds) of every done unit; exits naming a record that cannot be placed."""
    units = os.path.join(run, "units", "units")
    if not os.path.isdir(units):
        sys.exit(f"units-timeline: {run}: no units/units folder (expected the output folder of `edirl continuous`)")
    out = []
    for uid in sorted(os.listdir(units)):
        path = os.path.join(units, uid, "done.json")
        if not os.path.exists(path):
            continue
        with open(path, encoding="utf-8") as f:
            r = json.load(f)
        end = r.get("finished_at")
        if end is None:
            if not use_mtime:
                sys.exit(f"units-timeline: {path}: no finished_at (a record from before it was kept); --mtime uses the file's time")
            end = os.path.getmtime(path)
        out.append((r["kind"], end - r["seconds"], end, r["seconds"]))
    return out


def summary(rows, gap):
    """Span, unit-seconds, mean units in flight, per kind (count, unit-seconds), idle stretches longer than gap."""
    start = min(r[1] for r in rows)
    end = max(r[2] for r in rows)
    busy = sum(r[3] for r in rows)
    kinds = {}
    for k, _, _, s in rows:
        c = kinds.setdefault(k, [0, 0.0])
        c[0] += 1
        c[1] += s
    idle = []
    reach = start
    for _, s, e, _ in sorted(rows, key=lambda r: r[1]):
        if s - reach > gap:
            idle.append((reach, s))
        reach = max(reach, e)
    return {"start": start, "end": end, "span": end - start, "busy": busy, "in_flight": busy / max(end - start, 1e-9),
            "kinds": kinds, "idle": idle}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="the output folder of `edirl continuous`")
    ap.add_argument("--since", type=when, help="leave out units that started before this (Unix seconds or ISO date)")
    ap.add_argument("--mtime", action="store_true", help="done.json's modification time for records without finished_at")
    ap.add_argument("--gap", type=float, default=60.0, help="report stretches with no unit in flight longer than this (s)")
    a = ap.parse_args()
    rows = records(a.run, a.mtime)
    if a.since is not None:
        rows = [r for r in rows if r[1] >= a.since]
    if not rows:
        sys.exit(f"units-timeline: {a.run}: no done units" + (" after --since" if a.since is not None else ""))
    s = summary(rows, a.gap)
    iso = lambda t: dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    print(f"{len(rows)} units from {iso(s['start'])} to {iso(s['end'])}: span {s['span'] / 60:.1f} min, "
          f"{s['busy'] / 3600:.2f} unit-hours, {s['in_flight']:.2f} units in flight on average")
    for k, (n, sec) in sorted(s["kinds"].items()):
        print(f"  {k}: {n} units, {sec:.0f} unit-s, {sec / n:.1f} s each")
    for a0, a1 in s["idle"]:
        print(f"  nothing in flight from {iso(a0)} to {iso(a1)} ({(a1 - a0) / 60:.1f} min)")


if __name__ == "__main__":
    main()
