//! Designs (environment parameters) of the MuJoCo tasks, in the format of the published
//! `reference-env-sets/<task>/{demo,test}.json` files, and their application to a compiled model.
//!
//! Field grammar (as in the files; `XX` is 1-based and addresses index `XX - 1`, so `mass_02` is body 1, the torso):
//! - `params_id`: integer (missing in Swimmer demo 19, kept as `None`);
//! - `gravity`: `opt.gravity[2]`;
//! - `mass_XX`: `body_mass[XX-1]` (inertia is NOT rescaled, as in the reference code); bodies 1..nbody-1;
//! - `thickness_XX_y`: `geom_size[XX-1][1]`, the capsule **half-length** (collision extent only; inertia and body
//!   anchors stay as compiled); only capsule geoms are accepted;
//! - `thickness_XX_x` (Swimmer only): parsed and validated but **never applied**, like the reference code (where it
//!   raises a TypeError); kept in [`Design::unapplied`];
//! - `thickness_head` (Ant only): radius of the torso sphere, `geom_size[1][0]`;
//! - `disable_legN` (Ant only, N in 1..=4): zeroes ctrlrange and gear of actuators 2N-2 and 2N-1 (actuator order of
//!   ant.xml: hip_4, ankle_4, hip_1, ankle_1, ...; so `disable_leg1` disables the back-right leg's motors);
//! - `disabled`: zeroes ctrlrange and gear of every actuator (the uninformative design);
//! - `null` means "keep the model's default".
//!
//! Unknown fields, unknown bodies/geoms and non-positive or non-finite sizes and masses are rejected.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use mujoco_rs::prelude::{MjData, MjModel};
use serde_json::Value;

use crate::Task;

/// A parse or validation error, formatted `FILE: "ID".FIELD: message`.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignError {
    pub file: String,
    pub id: Option<String>,
    pub field: Option<String>,
    pub message: String,
}

impl fmt::Display for DesignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.file)?;
        match (&self.id, &self.field) {
            (Some(id), Some(field)) => write!(f, "\"{id}\".{field}: ")?,
            (Some(id), None) => write!(f, "\"{id}\": ")?,
            (None, Some(field)) => write!(f, "{field}: ")?,
            (None, None) => {}
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for DesignError {}

/// One design of one task. Indices are 0-based model ids.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Design {
    pub params_id: Option<i64>,
    /// z component of gravity; `None` keeps the model's -9.81.
    pub gravity: Option<f64>,
    /// body id -> mass.
    pub masses: BTreeMap<usize, f64>,
    /// geom id -> capsule half-length (`geom_size[id][1]`).
    pub half_lengths: BTreeMap<usize, f64>,
    /// geom id -> radius (`geom_size[id][0]`); Ant's `thickness_head`.
    pub radii: BTreeMap<usize, f64>,
    /// Ant legs 1..=4 whose two actuators are disabled.
    pub disabled_legs: Vec<usize>,
    /// Every actuator disabled.
    pub disabled: bool,
    /// Fields that were read but are not applied (Swimmer's `thickness_XX_x`), by field name.
    pub unapplied: BTreeMap<String, f64>,
}

/// A design together with its key in the file (`"0"`, `"1"`, ...), in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedDesign {
    pub key: String,
    pub design: Design,
}

/// Per-task table of what a design may address (checked against the XMLs by a test).
pub(crate) struct Layout {
    /// number of bodies including the world
    pub nbody: usize,
    /// geom ids that are capsules (valid `thickness_XX_y` targets)
    pub capsules: &'static [usize],
    pub nu: usize,
}

pub(crate) fn layout(task: Task) -> Layout {
    match task {
        Task::Hopper => Layout { nbody: 5, capsules: &[1, 2, 3, 4], nu: 3 },
        Task::HalfCheetah => Layout { nbody: 8, capsules: &[1, 2, 3, 4, 5, 6, 7, 8], nu: 6 },
        Task::Swimmer => Layout { nbody: 4, capsules: &[1, 2, 3], nu: 2 },
        Task::Ant => Layout { nbody: 14, capsules: &[2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13], nu: 8 },
        Task::Walker2d => Layout { nbody: 8, capsules: &[1, 2, 3, 4, 5, 6, 7], nu: 6 },
    }
}

fn positive(v: &Value, what: &str) -> Result<Option<f64>, String> {
    match v {
        Value::Null => Ok(None),
        Value::Number(n) => {
            let x = n.as_f64().ok_or_else(|| format!("{what} is not a number"))?;
            if x.is_finite() && x > 0.0 {
                Ok(Some(x))
            } else {
                Err(format!("{what} must be positive and finite, got {x}"))
            }
        }
        other => Err(format!("{what} must be a number or null, got {other}")),
    }
}

/// Parses `XX` of `prefix_XX...` as a 1-based two-digit index.
fn index_of(s: &str) -> Option<usize> {
    if s.len() == 2 && s.bytes().all(|b| b.is_ascii_digit()) {
        s.parse().ok()
    } else {
        None
    }
}

impl Design {
    /// The base design: nothing changed.
    pub fn base() -> Self {
        Design::default()
    }

    /// Parses one design object (the value of `"3": {...}`). Errors carry only the field; see
    /// [`parse_design_file`] for file/id context.
    pub fn from_value(task: Task, v: &Value) -> Result<Design, (Option<String>, String)> {
        let obj = v.as_object().ok_or((None, format!("a design must be a JSON object, got {v}")))?;
        let lay = layout(task);
        let mut d = Design::default();
        for (key, val) in obj {
            let err = |m: String| (Some(key.clone()), m);
            match key.as_str() {
                "params_id" => {
                    d.params_id = match val {
                        Value::Null => None,
                        Value::Number(n) => Some(n.as_i64().ok_or_else(|| err("must be an integer".into()))?),
                        _ => return Err(err(format!("must be an integer or null, got {val}"))),
                    }
                }
                "gravity" => {
                    d.gravity = match val {
                        Value::Null => None,
                        Value::Number(n) => {
                            let g = n.as_f64().filter(|g| g.is_finite()).ok_or_else(|| err("not finite".into()))?;
                            Some(g)
                        }
                        _ => return Err(err(format!("must be a number or null, got {val}"))),
                    }
                }
                "disabled" => d.disabled = val.as_bool().ok_or_else(|| err(format!("must be a boolean, got {val}")))?,
                "thickness_head" if task == Task::Ant => {
                    if let Some(r) = positive(val, "radius").map_err(err)? {
                        d.radii.insert(1, r);
                    }
                }
                k if k.starts_with("disable_leg") && task == Task::Ant => {
                    let leg: usize = match &k["disable_leg".len()..] {
                        s @ ("1" | "2" | "3" | "4") => s.parse().unwrap(),
                        _ => return Err(err("unknown leg (expected disable_leg1..disable_leg4)".into())),
                    };
                    if val.as_bool().ok_or_else(|| err(format!("must be a boolean, got {val}")))? {
                        d.disabled_legs.push(leg);
                    }
                }
                k if k.starts_with("mass_") => {
                    let body = index_of(&k[5..])
                        .filter(|&i| i >= 2 && i <= lay.nbody)
                        .map(|i| i - 1)
                        .ok_or_else(|| err(format!("unknown body (expected mass_02..mass_{:02})", lay.nbody)))?;
                    if let Some(m) = positive(val, "mass").map_err(err)? {
                        d.masses.insert(body, m);
                    }
                }
                k if k.starts_with("thickness_") => {
                    let rest = &k[10..];
                    let (num, axis) = rest.split_once('_').unwrap_or((rest, ""));
                    let geom = index_of(num)
                        .map(|i| i.wrapping_sub(1))
                        .filter(|g| lay.capsules.contains(g))
                        .ok_or_else(|| {
                            err(format!(
                                "unknown geom (capsules of {} are thickness_{:02}..thickness_{:02})",
                                task.name(),
                                lay.capsules[0] + 1,
                                lay.capsules[lay.capsules.len() - 1] + 1
                            ))
                        })?;
                    match axis {
                        "y" => {
                            if let Some(h) = positive(val, "half-length").map_err(err)? {
                                d.half_lengths.insert(geom, h);
                            }
                        }
                        "x" if task == Task::Swimmer => {
                            if let Some(r) = positive(val, "radius").map_err(err)? {
                                d.unapplied.insert(k.to_string(), r);
                            }
                        }
                        _ => return Err(err("unknown field (thickness fields end in _y; _x only for swimmer)".into())),
                    }
                }
                _ => return Err(err("unknown field".into())),
            }
        }
        d.disabled_legs.sort_unstable();
        Ok(d)
    }

    /// Applies the design to a compiled model in place, then recomputes the model's constants (`mj_setConst`).
    /// The model must be the task's model (checked: body, geom and actuator counts).
    pub fn apply(&self, task: Task, model: &mut MjModel) -> Result<(), String> {
        let lay = layout(task);
        if model.ffi().nbody as usize != lay.nbody || model.ffi().nu as usize != lay.nu {
            return Err(format!("model does not look like the {} model", task.name()));
        }
        if let Some(g) = self.gravity {
            model.opt_mut().gravity[2] = g;
        }
        for (&b, &m) in &self.masses {
            model.body_mass_mut()[b] = m;
        }
        let ngeom = model.ffi().ngeom as usize;
        for (&g, &h) in &self.half_lengths {
            if g >= ngeom {
                return Err(format!("geom {g} out of range"));
            }
            model.geom_size_mut()[g][1] = h;
        }
        for (&g, &r) in &self.radii {
            if g >= ngeom {
                return Err(format!("geom {g} out of range"));
            }
            model.geom_size_mut()[g][0] = r;
        }
        let mut off: Vec<usize> = self.disabled_legs.iter().flat_map(|&n| [2 * n - 2, 2 * n - 1]).collect();
        if self.disabled {
            off = (0..lay.nu).collect();
        }
        for a in off {
            model.actuator_ctrlrange_mut()[a] = [0.0, 0.0];
            model.actuator_gear_mut()[a] = [0.0; 6];
        }
        // Geom sizes also set the bounding sphere (`geom_rbound`) and box (`geom_aabb`) used by collision
        // culling; mj_setConst does not recompute them. Refresh them for edited capsules/spheres so a lengthened
        // capsule still collides at its ends (a deliberate fix: the reference's mujoco-py left them stale).
        for &g in self.half_lengths.keys().chain(self.radii.keys()) {
            let s = model.geom_size()[g];
            let (rbound, aabb) = if lay.capsules.contains(&g) {
                (s[0] + s[1], [0.0, 0.0, 0.0, s[0], s[0], s[0] + s[1]])
            } else {
                (s[0], [0.0, 0.0, 0.0, s[0], s[0], s[0]])
            };
            model.geom_rbound_mut()[g] = rbound;
            model.geom_aabb_mut()[g] = aabb;
        }
        let mut data = MjData::new(&mut *model);
        data.set_const();
        Ok(())
    }
}

/// Reads a `{demo,test}.json` design file: a JSON object mapping keys to designs. Keeps file order.
/// Duplicate keys: the last one wins (serde_json).
pub fn parse_design_file(task: Task, path: &Path) -> Result<Vec<NamedDesign>, DesignError> {
    let (file, text) = read_design_text(path)?;
    parse_design_str(task, &text, &file)
}

/// A design file's name (for messages) and text, or an error naming the file.
pub(crate) fn read_design_text(path: &Path) -> Result<(String, String), DesignError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| DesignError {
        file: file.clone(),
        id: None,
        field: None,
        message: format!("cannot read: {e}"),
    })?;
    Ok((file, text))
}

/// As [`parse_design_file`], from a string; `file` names it in errors.
pub fn parse_design_str(task: Task, text: &str, file: &str) -> Result<Vec<NamedDesign>, DesignError> {
    let mk = |id: Option<String>, field: Option<String>, message: String| DesignError {
        file: file.to_string(),
        id,
        field,
        message,
    };
    // Keys are kept in file order (serde_json `preserve_order`). They are NOT reliable ids: the published test
    // files use "20".."29" (hopper), "0".."9" (halfcheetah, ant) or "20","1".."9" (swimmer); `params_id` is.
    let v: Value = serde_json::from_str(text).map_err(|e| mk(None, None, format!("malformed JSON: {e}")))?;
    let obj = v.as_object().ok_or_else(|| mk(None, None, "expected a JSON object of designs".into()))?;
    let mut out = Vec::with_capacity(obj.len());
    for (key, val) in obj {
        let design = Design::from_value(task, val).map_err(|(field, msg)| mk(Some(key.clone()), field, msg))?;
        out.push(NamedDesign { key: key.clone(), design });
    }
    Ok(out)
}
