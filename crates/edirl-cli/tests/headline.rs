//! The paper's headline tabular result as a test that can fail: on the original maze, ED-BIRL's designed mazes
//! recover more goals than the fixed maze after three rounds, across seeds (paper Figure 1 / Section 6.1;
//! docs/results.md: ED 3/3 goals in every seed at the paper's scale, fixed 1). Run here at 30,000 MCMC steps per
//! round (the authors' budget is 100,000, edirl's default 300,000; both with the default quarter burn-in since
//! 2026-12-22, rerun then) and three seeds, about half a minute.

use serde_json::Value;
use std::process::Command;

#[test]
fn ed_birl_recovers_more_goals_than_the_fixed_maze() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("maze").display().to_string();
    let args = [
        "--quiet",
        "--json",
        "--seed",
        "0",
        "maze",
        "--seeds",
        "3",
        "--mcmc-steps",
        "30000",
        "--figures",
        "none",
        "--out",
        &out,
    ];
    let o = Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).output().expect("run edirl");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<Value> = serde_json::from_slice(&o.stdout).expect("--json prints the per-round table");
    let last = |method: &str| -> (f64, f64) {
        let r = rows.iter().filter(|r| r["method"] == method).max_by_key(|r| r["round"].as_u64()).expect(method);
        (r["goals_recovered"][0].as_f64().unwrap(), r["test_loss"][0].as_f64().unwrap())
    };
    let (ed_goals, ed_loss) = last("ed");
    let (fixed_goals, fixed_loss) = last("fixed");
    eprintln!(
        "after 3 rounds: ED {ed_goals} goals, loss {ed_loss:.3}; fixed {fixed_goals} goals, loss {fixed_loss:.3}"
    );
    // Three goals exist; the fixed maze's expert only ever shows the nearest one.
    assert!(ed_goals >= fixed_goals + 1.0, "ED {ed_goals} goals vs fixed {fixed_goals}");
    assert!(ed_loss < fixed_loss, "ED's test loss {ed_loss} is not below the fixed maze's {fixed_loss}");
}
