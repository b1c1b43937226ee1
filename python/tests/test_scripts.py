"""The analysis scripts under scripts/ on hand-made reports (no package import needed)."""

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "paired-seeds.py"


def report(tmp_path, runs, selections):
    rep = {
        "plan": {"profile": {"rounds": 2, "per_round": 1}},
        "runs": [
            {"method": m, "seed": s, "demos": demos, "sets": {"test": [[f"test:{k}", 0.0, v] for k, v in enumerate(vals)]}}
            for (m, s, demos, vals) in runs
        ],
        "selections": selections,
    }
    p = tmp_path / "report.json"
    p.write_text(json.dumps(rep))
    return p


def run(*args):
    out = subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_paired_differences_by_hand(tmp_path):
    # ED - AIRL per seed: (60 - 50), (40 - 50), (80 - 50) = 10, -10, 30: mean 10, sd 20, se 20 / sqrt(3).
    p = report(
        tmp_path,
        [
            ("ed", 0, 2, [50, 70]),
            ("ed", 1, 2, [40, 40]),
            ("ed", 2, 2, [80, 80]),
            ("ed", 2, 1, [0, 0]),  # an intermediate round of the budget figure: ignored
            ("airl", 0, 2, [50, 50]),
            ("airl", 1, 2, [50, 50]),
            ("airl", 2, 2, [50, 50]),
        ],
        {},
    )
    out = run(p, "--against", "airl")
    line = next(l for l in out.splitlines() if l.startswith("| airl | test |"))
    assert "| 3 | +10.0 ± 11.5 | 2 of 3 | 0.87 |" in line, out


def test_chosen_splits_runs_by_the_designs_they_used(tmp_path):
    p = report(
        tmp_path,
        [("ed", 0, 2, [10, 30]), ("ed", 1, 2, [60, 60]), ("dr", 0, 2, [80, 100]), ("airl", 0, 2, [1, 1]),
         ("rime", 0, 2, [0, 0])],
        # RIME deploys one policy trained on DR's designs: not a design-choosing run of its own.
        {"ed/seed-0": ["demo:0", "demo:5"], "ed/seed-1": ["demo:0", "demo:3"], "dr/seed-0": ["demo:0", "demo:3"],
         "rime/seed-0": ["demo:0", "demo:3"]},
    )
    out = run(p, "--chosen")
    assert out.startswith("3 runs (dr, ed)"), out
    rows = {l.split("|")[1].strip(): l for l in out.splitlines() if l.startswith("| demo:")}
    assert "| demo:5 | 1 | 20.0 / 75.0 |" in rows["demo:5"], out
    assert "| demo:3 | 2 | 75.0 / 20.0 |" in rows["demo:3"], out
    assert "| demo:0 | 3 | 56.7 / nan |" in rows["demo:0"], out


TRUE_REGRET = Path(__file__).resolve().parents[2] / "scripts" / "ed-true-regret.py"


def ed_run(tmp_path, rounds):
    """A hand-made ED folder: `rounds` maps a round to [(design, regret estimate, mean true return or None)]; the
    best guess of the round before is unit `best-{round - 1}`, its policy in a design returns the given value."""
    levels = {"demo:1": {"random": 0.0, "expert": 2.0}, "demo:2": {"random": 1.0, "expert": 3.0},
              "demo:3": {"random": 0.0, "expert": 1.0}}
    cands = {str(r): [{"design": d, "regret": e} for d, e, _ in cs] for r, cs in rounds.items()}
    (tmp_path / "report.json").write_text(json.dumps({"levels": levels, "candidates": {"ed/seed-0": cands}}))
    (tmp_path / "ed" / "seed-0").mkdir(parents=True)
    last = max(rounds)
    (tmp_path / "ed" / "seed-0" / "rounds.jsonl").write_text(
        "".join(json.dumps({"round": r, "belief": {"best": f"best-{r}"}}) + "\n" for r in range(1, last + 1)))
    units = tmp_path / "units" / "units"
    for r, cs in rounds.items():
        for d, _, ret in cs:
            if ret is None:
                continue
            u = units / f"pol-{r}-{d}"
            u.mkdir(parents=True)
            spec = {"kind": "policy", "params": {"design": d}, "inputs": {"reward": {"unit": f"best-{r - 1}"}}}
            (u / "spec.json").write_text(json.dumps(spec))
            (u / "done.json").write_text("{}")
            # two rollouts around the mean: the script must average them
            (u / "trajectories.jsonl").write_text(
                json.dumps({"return": ret - 0.25}) + "\n" + json.dumps({"return": ret + 0.25}) + "\n")
    # an unfinished policy unit must be ignored
    (units / "partial").mkdir()
    (units / "partial" / "spec.json").write_text(json.dumps(
        {"kind": "policy", "params": {"design": "demo:1"}, "inputs": {"reward": {"unit": "best-1"}}}))
    return tmp_path


def test_true_regret_by_hand(tmp_path):
    # Round 2: true regrets demo:1 2 - 0.5 = 1.5, demo:2 3 - 2.5 = 0.5, the disabled demo:19 0; the estimates rank
    # them alike (rho +1) and the pick is the truly worst. Round 3: demo:1 2 - 1.5 = 0.5, demo:3 1 - 0.0 = 1.0, the
    # estimates rank them the other way (rho -1) and the pick is not the worst.
    run_dir = ed_run(tmp_path, {
        2: [("demo:1", 0.9, 0.5), ("demo:2", 0.4, 2.5), ("demo:19", 0.0, None)],
        3: [("demo:1", 0.7, 1.5), ("demo:3", 0.2, 0.0)],
    })
    out = subprocess.run([sys.executable, str(TRUE_REGRET), str(run_dir)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == ("ed/seed-0 round 2: rho +1.00; picked demo:1 (true regret 1.50), truly worst demo:1 "
                        "(1.50), candidates' mean 0.67"), out.stdout
    assert lines[1].startswith("ed/seed-0 round 3: rho -1.00; picked demo:1 (true regret 0.50), truly worst demo:3"), out.stdout
    # mean rho 0; 1 hit against chance 1/3 + 1/2; picks (1.5 + 0.5) / 2 against means (0.667 + 0.75) / 2
    assert lines[-1] == ("2 rounds (absolute true regret): mean Spearman rho +0.000; the pick was the truly worst "
                         "candidate in 1 (chance 0.8); true regret of the pick 1.000 against the candidates' mean "
                         "0.708"), out.stdout
    norm = subprocess.run([sys.executable, str(TRUE_REGRET), str(run_dir), "--normalised"], capture_output=True, text=True)
    # normalised: round 2 demo:1 1.5 / 2 = 0.75, demo:2 0.5 / 2 = 0.25
    assert "picked demo:1 (true regret 0.75), truly worst demo:1 (0.75)" in norm.stdout.splitlines()[0], norm.stdout


def test_true_regret_refuses_a_folder_without_ed(tmp_path):
    (tmp_path / "report.json").write_text(json.dumps({"levels": {}, "candidates": {}}))
    out = subprocess.run([sys.executable, str(TRUE_REGRET), str(tmp_path)], capture_output=True, text=True)
    assert out.returncode != 0 and "no ED candidates" in out.stderr, out
    missing = subprocess.run([sys.executable, str(TRUE_REGRET), str(tmp_path / "nowhere")], capture_output=True, text=True)
    assert missing.returncode != 0 and "report.json" in missing.stderr, missing


TIMELINE = SCRIPT.parent / "units-timeline.py"


def timeline_run(tmp_path, units):
    """A run folder whose done units are (kind, seconds, finished_at or None, mtime or None)."""
    for k, (kind, seconds, finished, mtime) in enumerate(units):
        d = tmp_path / "units" / "units" / f"u{k}"
        d.mkdir(parents=True)
        rec = {"kind": kind, "seconds": seconds}
        if finished is not None:
            rec["finished_at"] = finished
        (d / "done.json").write_text(json.dumps(rec))
        if mtime is not None:
            os.utime(d / "done.json", (mtime, mtime))
    # a unit in flight (no done.json) is not counted
    (tmp_path / "units" / "units" / "running").mkdir()
    return tmp_path


def test_timeline_by_hand(tmp_path):
    # Two slots: a 0-100, b 0-60, c 60-160, then nothing until d 400-450. Span 450 s, 310 unit-s, 0.69 in flight,
    # one idle stretch 160-400 (4.0 min); with --since 300 only d: span 50 s, one unit in flight.
    t = 1_800_000_000.0
    run_dir = timeline_run(tmp_path, [("airl", 100.0, t + 100, None), ("policy", 60.0, t + 60, None),
                                      ("policy", 100.0, t + 160, None), ("evaluate", 50.0, t + 450, None)])
    out = subprocess.run([sys.executable, str(TIMELINE), str(run_dir)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("4 units from ") and lines[0].endswith(
        ": span 7.5 min, 0.09 unit-hours, 0.69 units in flight on average"), out.stdout
    assert "  policy: 2 units, 160 unit-s, 80.0 s each" in lines, out.stdout
    assert lines[-1].endswith("(4.0 min)") and "nothing in flight" in lines[-1], out.stdout
    since = subprocess.run([sys.executable, str(TIMELINE), str(run_dir), "--since", str(t + 300)],
                           capture_output=True, text=True)
    assert since.stdout.splitlines()[0].endswith(": span 0.8 min, 0.01 unit-hours, 1.00 units in flight on average"), since


def test_timeline_needs_finished_at_or_mtime(tmp_path):
    t = 1_800_000_000.0
    run_dir = timeline_run(tmp_path, [("expert", 30.0, None, t + 30), ("expert", 30.0, None, t + 60)])
    out = subprocess.run([sys.executable, str(TIMELINE), str(run_dir)], capture_output=True, text=True)
    assert out.returncode != 0 and "no finished_at" in out.stderr and "--mtime" in out.stderr, out
    mt = subprocess.run([sys.executable, str(TIMELINE), str(run_dir), "--mtime"], capture_output=True, text=True)
    assert mt.returncode == 0 and ": span 1.0 min, 0.02 unit-hours, 1.00 units in flight" in mt.stdout, mt
    empty = subprocess.run([sys.executable, str(TIMELINE), str(tmp_path / "nowhere")], capture_output=True, text=True)
    assert empty.returncode != 0 and "no units/units folder" in empty.stderr, empty
