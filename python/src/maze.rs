//! The discrete maze experiment (paper Section 6.1), as `edirl maze` runs it for one seed.

use crate::convert::{strict_json, value_error};
use edirl_design::Chooser;
use edirl_envs::maze::{load_maze, MazeLayout};
use edirl_experiments::maze::{aggregate, run_method, test_mazes, MazeConfig};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::Path;

fn layout(name: &str) -> Result<MazeLayout, String> {
    match name {
        "original" => Ok(MazeLayout::original()),
        "lava-bars" | "lava_bars" => Ok(MazeLayout::lava_bars()),
        text if text.contains('\n') => MazeLayout::parse(text).map_err(|e| format!("layout: {e}")),
        path => load_maze(Path::new(path)).map_err(|e| format!("layout: {e}")),
    }
}

fn method(name: &str) -> Result<Chooser, String> {
    match name {
        "ed" => Ok(Chooser::Ed),
        "dr" => Ok(Chooser::Dr),
        "fixed" => Ok(Chooser::Fixed),
        "info" => Ok(Chooser::Info),
        other => Err(format!("methods: unknown method `{other}` (expected `ed`, `dr`, `fixed` or `info`)")),
    }
}

/// Run the maze experiment for one seed and return its summary as plain Python objects (what ``edirl maze``
/// writes to ``summary.json``: ``layout``, ``settings``, ``seed``, ``runs`` (one per method, each with its
/// ``rounds``) and ``aggregate``).
///
/// ``layout`` is ``"original"``, ``"lava-bars"``, a maze as text, or a maze file. ``settings`` are fields of
/// the experiment's settings (``rounds``, ``trajectories_per_round``, ``mcmc_steps`` (default 300,000 per round),
/// ``burn_in_fraction`` (default 0.25; the authors' code: 100,000 and 0.5), ``chains``,
/// ``design_samples``, ``candidates``, ``test_mazes``, ``design``, ...); unknown names and bad values raise
/// ``ValueError`` naming the field.
#[pyfunction]
#[pyo3(signature = (layout = "original", methods = vec!["ed".to_string(), "dr".to_string(), "fixed".to_string()], seed = 0, **settings))]
#[pyo3(text_signature = "(layout='original', methods=('ed', 'dr', 'fixed'), seed=0, **settings)")]
pub fn maze_experiment<'py>(
    py: Python<'py>,
    layout: &str,
    methods: Vec<String>,
    seed: u64,
    settings: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let json = py.import("json")?;
    let base = self::layout(layout).map_err(value_error)?;
    if !base.reachable_goal() {
        return Err(value_error("layout: no goal is reachable from the start"));
    }
    let mut value = serde_json::to_value(MazeConfig::default()).map_err(|e| value_error(e.to_string()))?;
    if let Some(s) = settings {
        // Each setting is written as JSON on its own, so an error names the setting.
        let obj = value.as_object_mut().expect("MazeConfig serialises to an object");
        for (k, v) in s.iter() {
            let key: String = k.str()?.extract()?;
            let v = strict_json(&v, &key, "must be finite numbers and JSON values")?;
            obj.insert(key, v);
        }
    }
    let mut cfg: MazeConfig = serde_json::from_value(value).map_err(|e| value_error(format!("settings: {e}")))?;
    cfg.methods = methods.iter().map(|m| method(m)).collect::<Result<_, _>>().map_err(value_error)?;
    cfg.validate().map_err(value_error)?;
    let runs = crate::interrupt::interruptible(py, || {
        let tests = test_mazes(&base, &cfg, seed);
        cfg.methods
            .iter()
            .map(|&m| {
                run_method(&base, &cfg, m, seed, &tests, &[], &(), &mut |_| Ok(()))
                    .map_err(|e| format!("method {}: {e}", m.name()))
            })
            .collect::<Result<Vec<_>, String>>()
    })?
    .map_err(value_error)?;
    let summary = serde_json::json!({
        "layout": base.to_text(),
        "settings": cfg,
        "seed": seed,
        "aggregate": aggregate(std::slice::from_ref(&runs)),
        "runs": runs,
    });
    let text = serde_json::to_string(&summary).map_err(|e| value_error(e.to_string()))?;
    json.call_method1("loads", (text,))
}
