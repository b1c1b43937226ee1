"""The analysis scripts under scripts/ on hand-made reports (no package import needed)."""

import json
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
