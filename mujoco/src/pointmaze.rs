//! The continuous point-mass maze (paper Section 6.2; reference notes, section 1), on MuJoCo.
//!
//! Model ([`mjcf`]): timestep 0.01, Euler, gravity 0, solver iterations 20, frame skip 5 (dt = 0.05 s); joint
//! damping 1; geom defaults density 1000, condim 1 (frictionless), margin 0.002. A ball (sphere, radius 0.03, mass
//! 0.1131 from the density) starts at (0.3, 0) on two slide joints driven by motors (gear 1, ctrl in [-1, 1]). A
//! border square [-0.1, 0.6]² and up to 4 design walls are capsules of radius 0.02. Three targets at (0, .3),
//! (.5, .3), (.3, .5) are non-colliding spheres. Collision filter: the ball has contype 1 / conaffinity 1, walls
//! contype 2 / conaffinity 1, so only ball-wall contacts exist and the ball centre stays 0.05 from any wall line.
//!
//! Observation (5-d): the ball's (x, y) from `data.xpos` (which lags qpos by one substep after a step, as
//! `get_body_com` does in the reference), then the discovered flags d0, d1, d2.
//!
//! Reward, on the **pre-step** state: for the first target i (in order) with 1e-8 < ‖p − target_i‖ ≤ 0.075 (3-D,
//! p = the ball's xpos before the step), d_i = 1, target i moves to (−1, −1, −1) (so it never pays again), +1, and
//! checking stops; plus −0.001·Σa² (the action as given). Actions are written to `ctrl` unclipped; MuJoCo clamps
//! them to ctrlrange. `terminated` is always false; `truncated` after [`PointMaze::max_steps`] (250) steps.
//!
//! Reset: qpos = 0 (the start), qvel ~ U(±0.01) from the seed, flags cleared and targets back in place.
//!
//! Choices where the notes are silent: all walls (border and design) lie in the plane z = 0, the ball's plane, so
//! contact happens at an in-plane distance of 0.05; targets are at z = 0. A disabled design zeroes ctrlrange and gear
//! of both motors after compilation (MuJoCo rejects an empty ctrlrange in XML).

use std::fmt::Write as _;
use std::path::Path;

use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::design::DesignError;
use crate::env::Step;
use crate::rng::Rng;
use crate::snapshot;

/// Targets' positions, in order (d0, d1, d2).
pub const TARGETS: [[f64; 3]; 3] = [[0.0, 0.3, 0.0], [0.5, 0.3, 0.0], [0.3, 0.5, 0.0]];
/// Where a discovered target is moved to.
pub const TARGET_GONE: [f64; 3] = [-1.0, -1.0, -1.0];
/// The ball's start.
pub const START: [f64; 2] = [0.3, 0.0];
/// Reach radius of a target (inclusive) and the lower bound (exclusive) of the reference's check.
pub const REACH: f64 = 0.075;
pub const REACH_MIN: f64 = 1e-8;
/// Border square [-0.1, 0.6]².
pub const BORDER: (f64, f64) = (-0.1, 0.6);
pub const WALL_RADIUS: f64 = 0.02;
pub const BALL_RADIUS: f64 = 0.03;
pub const FRAME_SKIP: usize = 5;
pub const TIMESTEP: f64 = 0.01;
/// The reference's episode length (`--timelimit 250`).
pub const MAX_STEPS: usize = 250;
pub const ACTION_COST: f64 = 1e-3;

/// One design of the maze, with exactly the fields of `reference-env-sets/maze/{demo,test}.json`.
/// Missing `wall_k` means off; a wall's coordinates may be missing only when it is off.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MazeDesign {
    pub params_id: i64,
    #[serde(default)]
    pub disabled: bool,
    #[serde(default)]
    pub wall_1: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_1_x1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_1_y1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_1_x2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_1_y2: Option<f64>,
    #[serde(default)]
    pub wall_2: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_2_x1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_2_y1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_2_x2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_2_y2: Option<f64>,
    #[serde(default)]
    pub wall_3: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_3_x1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_3_y1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_3_x2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_3_y2: Option<f64>,
    #[serde(default)]
    pub wall_4: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_4_x1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_4_y1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_4_x2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_4_y2: Option<f64>,
}

/// A wall segment (x1, y1)-(x2, y2).
pub type Wall = [f64; 4];

impl MazeDesign {
    /// The base design (no walls, enabled) with the given id.
    pub fn base(params_id: i64) -> Self {
        MazeDesign { params_id, ..Default::default() }
    }

    /// Sets wall `k` (1..=4) on, from (x1, y1) to (x2, y2).
    ///
    /// # Panics
    /// If `k` is not in 1..=4.
    pub fn with_wall(mut self, k: usize, w: Wall) -> Self {
        let w = w.map(Some);
        let (on, x1, y1, x2, y2) = self.wall_fields_mut(k);
        *on = true;
        (*x1, *y1, *x2, *y2) = (w[0], w[1], w[2], w[3]);
        self
    }

    fn wall_fields(&self, k: usize) -> (bool, [Option<f64>; 4]) {
        match k {
            1 => (self.wall_1, [self.wall_1_x1, self.wall_1_y1, self.wall_1_x2, self.wall_1_y2]),
            2 => (self.wall_2, [self.wall_2_x1, self.wall_2_y1, self.wall_2_x2, self.wall_2_y2]),
            3 => (self.wall_3, [self.wall_3_x1, self.wall_3_y1, self.wall_3_x2, self.wall_3_y2]),
            4 => (self.wall_4, [self.wall_4_x1, self.wall_4_y1, self.wall_4_x2, self.wall_4_y2]),
            _ => panic!("wall index {k} not in 1..=4"),
        }
    }

    #[allow(clippy::type_complexity)]
    fn wall_fields_mut(
        &mut self,
        k: usize,
    ) -> (&mut bool, &mut Option<f64>, &mut Option<f64>, &mut Option<f64>, &mut Option<f64>) {
        match k {
            1 => (&mut self.wall_1, &mut self.wall_1_x1, &mut self.wall_1_y1, &mut self.wall_1_x2, &mut self.wall_1_y2),
            2 => (&mut self.wall_2, &mut self.wall_2_x1, &mut self.wall_2_y1, &mut self.wall_2_x2, &mut self.wall_2_y2),
            3 => (&mut self.wall_3, &mut self.wall_3_x1, &mut self.wall_3_y1, &mut self.wall_3_x2, &mut self.wall_3_y2),
            4 => (&mut self.wall_4, &mut self.wall_4_x1, &mut self.wall_4_y1, &mut self.wall_4_x2, &mut self.wall_4_y2),
            _ => panic!("wall index {k} not in 1..=4"),
        }
    }

    /// Checks the design: every switched-on wall has four finite coordinates and non-zero length.
    /// Errors carry the offending field name.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for k in 1..=4 {
            let (on, c) = self.wall_fields(k);
            for (name, v) in ["x1", "y1", "x2", "y2"].iter().zip(c) {
                match v {
                    Some(x) if !x.is_finite() => return Err((format!("wall_{k}_{name}"), "must be finite".into())),
                    None if on => {
                        return Err((format!("wall_{k}_{name}"), format!("missing, but wall_{k} is switched on")))
                    }
                    _ => {}
                }
            }
            if on {
                let w = c.map(|v| v.unwrap());
                if w[0] == w[2] && w[1] == w[3] {
                    return Err((format!("wall_{k}"), "wall has zero length".into()));
                }
            }
        }
        Ok(())
    }

    /// The switched-on walls, in order wall_1..wall_4. Call [`Self::validate`] first (missing coordinates of a
    /// switched-on wall read as 0).
    pub fn walls(&self) -> Vec<Wall> {
        (1..=4)
            .filter_map(|k| {
                let (on, c) = self.wall_fields(k);
                on.then(|| c.map(|v| v.unwrap_or(0.0)))
            })
            .collect()
    }
}

fn field_err(file: &str, id: &str, field: Option<String>, message: String) -> DesignError {
    DesignError { file: file.to_string(), id: Some(id.to_string()), field, message }
}

/// Checks one design object's keys and value types, so errors name the field.
fn check_fields(obj: &serde_json::Map<String, Value>) -> Result<(), (Option<String>, String)> {
    for (key, val) in obj {
        let err = |m: String| Err((Some(key.clone()), m));
        let wall = key.strip_prefix("wall_").and_then(|r| {
            let (k, rest) = r.split_at(1.min(r.len()));
            matches!(k, "1" | "2" | "3" | "4").then_some(rest)
        });
        match (key.as_str(), wall) {
            ("params_id", _) => {
                if val.as_i64().is_none() {
                    return err(format!("must be an integer, got {val}"));
                }
            }
            ("disabled", _) | (_, Some("")) => {
                if !val.is_boolean() {
                    return err(format!("must be a boolean, got {val}"));
                }
            }
            (_, Some("_x1" | "_y1" | "_x2" | "_y2")) => {
                if !(val.is_number() || val.is_null()) {
                    return err(format!("must be a number, got {val}"));
                }
            }
            _ => {
                return err(
                    "unknown field (expected params_id, disabled, wall_K, wall_K_x1/y1/x2/y2 with K in 1..=4)".into()
                )
            }
        }
    }
    Ok(())
}

/// Reads `reference-env-sets/maze/{demo,test}.json`: a JSON object mapping keys to designs, in file order.
/// Returns (key, design) pairs; keys are the file's ("0".."9" in test.json), ids are `params_id` (20..29 there).
pub fn parse_maze_designs(path: &Path) -> Result<Vec<(String, MazeDesign)>, DesignError> {
    let (file, text) = crate::design::read_design_text(path)?;
    parse_maze_designs_str(&text, &file)
}

/// As [`parse_maze_designs`], from a string; `file` names it in errors.
pub fn parse_maze_designs_str(text: &str, file: &str) -> Result<Vec<(String, MazeDesign)>, DesignError> {
    let top = |message: String| DesignError { file: file.to_string(), id: None, field: None, message };
    let v: Value = serde_json::from_str(text).map_err(|e| top(format!("malformed JSON: {e}")))?;
    let obj = v.as_object().ok_or_else(|| top("expected a JSON object of designs".into()))?;
    let mut out = Vec::with_capacity(obj.len());
    for (key, val) in obj {
        let o =
            val.as_object().ok_or_else(|| field_err(file, key, None, format!("must be a JSON object, got {val}")))?;
        check_fields(o).map_err(|(f, m)| field_err(file, key, f, m))?;
        let d: MazeDesign = serde_json::from_value(val.clone()).map_err(|e| {
            let msg = e.to_string();
            // serde names a missing field between backticks
            let field = msg.split('`').nth(1).map(str::to_string);
            field_err(file, key, field, msg)
        })?;
        d.validate().map_err(|(f, m)| field_err(file, key, Some(f), m))?;
        out.push((key.clone(), d));
    }
    Ok(out)
}

/// The MJCF of a design (the `disabled` flag is applied after compilation, see [`load_maze_model`]).
pub fn mjcf(design: &MazeDesign) -> String {
    let (lo, hi) = BORDER;
    let mut walls: Vec<(String, Wall)> = vec![
        ("border_s".into(), [lo, lo, hi, lo]),
        ("border_e".into(), [hi, lo, hi, hi]),
        ("border_n".into(), [hi, hi, lo, hi]),
        ("border_w".into(), [lo, hi, lo, lo]),
    ];
    for k in 1..=4 {
        let (on, c) = design.wall_fields(k);
        if on {
            walls.push((format!("wall_{k}"), c.map(|v| v.unwrap_or(0.0))));
        }
    }
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<mujoco model="point_mass_maze">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="{TIMESTEP}" gravity="0 0 0" iterations="20" integrator="Euler"/>
  <default>
    <joint damping="1" limited="false"/>
    <geom friction=".5 .1 .1" density="1000" margin="0.002" condim="1" contype="2" conaffinity="1"/>
  </default>
  <worldbody>
    <body name="particle" pos="{} {} 0">
      <geom name="particle_geom" type="sphere" size="{BALL_RADIUS}" contype="1" conaffinity="1" rgba="0 0 1 1"/>
      <site name="particle_site" pos="0 0 0" size="0.01"/>
      <joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
    </body>
"#,
        START[0], START[1]
    );
    for (i, t) in TARGETS.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"    <body name="target_{i}" pos="{} {} {}">
      <geom name="target_{i}_geom" type="sphere" size="0.02" contype="0" conaffinity="0" rgba="0 1 0 1"/>
    </body>"#,
            t[0], t[1], t[2]
        );
    }
    for (name, w) in &walls {
        let _ = writeln!(
            s,
            r#"    <geom name="{name}" type="capsule" fromto="{} {} 0 {} {} 0" size="{WALL_RADIUS}" rgba="0.9 0.4 0.6 1"/>"#,
            w[0], w[1], w[2], w[3]
        );
    }
    s.push_str(
        r#"  </worldbody>
  <actuator>
    <motor joint="ball_x" ctrlrange="-1 1" ctrllimited="true" gear="1"/>
    <motor joint="ball_y" ctrlrange="-1 1" ctrllimited="true" gear="1"/>
  </actuator>
</mujoco>
"#,
    );
    s
}

/// Compiles a design's model (validating it first); a disabled design gets ctrlrange and gear zeroed.
pub fn load_maze_model(design: &MazeDesign) -> Result<MjModel, String> {
    design.validate().map_err(|(f, m)| format!("design {}: {f}: {m}", design.params_id))?;
    crate::install_warning_handler();
    let mut model = MjModel::from_xml_string(&mjcf(design))
        .map_err(|e| format!("design {}: cannot load the maze model: {e:?}", design.params_id))?;
    if design.disabled {
        for a in 0..model.ffi().nu as usize {
            model.actuator_ctrlrange_mut()[a] = [0.0, 0.0];
            model.actuator_gear_mut()[a] = [0.0; 6];
        }
        let mut data = MjData::new(&mut model);
        data.set_const();
    }
    Ok(model)
}

/// The point-mass maze environment of one design. `Send`, so one per worker thread.
pub struct PointMaze {
    design: MazeDesign,
    data: MjData<Box<MjModel>>,
    ball: usize,
    targets: [[f64; 3]; 3],
    flags: [bool; 3],
    rng: Rng,
    steps: usize,
    /// Truncation length (default [`MAX_STEPS`]); the reference's training noise (±10) is left to the caller.
    pub max_steps: usize,
}

impl std::fmt::Debug for PointMaze {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointMaze").field("design", &self.design).field("flags", &self.flags).finish()
    }
}

impl PointMaze {
    pub const OBS_DIM: usize = 5;
    pub const ACTION_DIM: usize = 2;

    /// Builds the design's model and resets it with seed 0.
    pub fn new(design: &MazeDesign) -> Result<Self, String> {
        let model = load_maze_model(design)?;
        let ball = model.name_to_id(MjtObjBase::mjOBJ_BODY, "particle").ok_or("no particle body")?;
        let mut env = PointMaze {
            design: design.clone(),
            data: MjData::new(Box::new(model)),
            ball,
            targets: TARGETS,
            flags: [false; 3],
            rng: Rng::new(0),
            steps: 0,
            max_steps: MAX_STEPS,
        };
        env.reset(0);
        Ok(env)
    }

    pub fn design(&self) -> &MazeDesign {
        &self.design
    }
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }
    /// Raw access for tests and tools; call `forward` after edits.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }
    /// Seconds of simulated time per step (0.05).
    pub fn dt(&self) -> f64 {
        self.model().opt().timestep * FRAME_SKIP as f64
    }
    /// Per-actuator (low, high) control range; (0, 0) for a disabled design.
    pub fn action_bounds(&self) -> Vec<(f64, f64)> {
        self.model().actuator_ctrlrange().iter().map(|r| (r[0], r[1])).collect()
    }
    pub fn elapsed_steps(&self) -> usize {
        self.steps
    }
    /// The discovered flags d0..d2.
    pub fn flags(&self) -> [bool; 3] {
        self.flags
    }
    /// Current target positions ([`TARGET_GONE`] once discovered).
    pub fn targets(&self) -> [[f64; 3]; 3] {
        self.targets
    }
    /// The ball's position from `data.xpos` (what the observation and the reward see).
    pub fn ball_xpos(&self) -> [f64; 3] {
        self.data.xpos()[self.ball]
    }
    /// The ball's true position, START + qpos.
    pub fn ball_qpos(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [START[0] + q[0], START[1] + q[1]]
    }

    /// Resets: qpos = 0, qvel ~ U(±0.01) from `seed`, flags cleared, targets restored. Returns the observation.
    pub fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.rng = Rng::new(seed);
        self.steps = 0;
        self.flags = [false; 3];
        self.targets = TARGETS;
        self.data.reset();
        let v = [self.rng.uniform(-0.01, 0.01), self.rng.uniform(-0.01, 0.01)];
        self.set_state(&[0.0, 0.0], &v);
        self.obs()
    }

    /// Sets qpos (relative to the start) and qvel and runs `mj_forward`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// (x, y, d0, d1, d2).
    pub fn obs(&self) -> Vec<f64> {
        let p = self.ball_xpos();
        let f = self.flags.map(|b| if b { 1.0 } else { 0.0 });
        vec![p[0], p[1], f[0], f[1], f[2]]
    }

    /// Target reward of the current (pre-step) state; marks the target found.
    fn discover(&mut self) -> f64 {
        let p = self.ball_xpos();
        for i in 0..3 {
            let t = self.targets[i];
            let d = ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt();
            if REACH_MIN < d && d <= REACH {
                self.flags[i] = true;
                self.targets[i] = TARGET_GONE;
                return 1.0;
            }
        }
        0.0
    }

    /// The complete state that [`Self::step`] depends on, for exact checkpoints: MuJoCo's full integration state
    /// (`mjSTATE_INTEGRATION`, with the solver's warm start), the body positions `xpos` (the reward and the
    /// observation read the ball's `xpos`, which lags qpos by a substep), the discovered flags (the targets' positions
    /// follow from them), the step counter and [`Self::max_steps`]. The reset-noise generator is not included: `step`
    /// never draws from it, and `reset(seed)` reseeds it. After [`Self::restore`] on a maze of the same design,
    /// `step(a)` returns bitwise what this one's would.
    ///
    /// ```text
    /// {"env": "point_maze", "steps": 30, "max_steps": 250, "flags": [bool, bool, bool], "state": [f64...],
    ///  "xpos": [f64...]}
    /// ```
    pub fn snapshot(&self) -> Value {
        serde_json::json!({
            "env": "point_maze",
            "steps": self.steps,
            "max_steps": self.max_steps,
            "flags": self.flags,
            "state": snapshot::numbers(snapshot::read_state(&self.data)),
            "xpos": snapshot::numbers(self.data.xpos().iter().flatten().copied()),
        })
    }

    /// Restores a [`Self::snapshot`] taken of a maze of the same design. Everything is checked before anything is
    /// changed; errors name the field (e.g. a wrong length).
    pub fn restore(&mut self, snap: &Value) -> Result<(), String> {
        let what = "point-maze";
        let obj = snapshot::object(snap, what)?;
        let env = snapshot::str_of(obj, what, "env")?;
        if env != "point_maze" {
            return Err(format!("{what} snapshot: env: {env:?}, expected \"point_maze\""));
        }
        let steps = snapshot::count_of(obj, what, "steps")?;
        let max_steps = snapshot::count_of(obj, what, "max_steps")?;
        let flags_v = snapshot::field(obj, what, "flags")?;
        let flags: [bool; 3] = serde_json::from_value(flags_v.clone())
            .map_err(|_| format!("{what} snapshot: flags: expected 3 booleans, got {flags_v}"))?;
        let nbody = self.model().ffi().nbody as usize;
        let state = snapshot::numbers_of(obj, what, "state", snapshot::state_len(&self.data))?;
        let xpos = snapshot::numbers_of(obj, what, "xpos", 3 * nbody)?;
        snapshot::write_state(&mut self.data, &state, &xpos, &[])?;
        (self.steps, self.max_steps, self.flags) = (steps, max_steps, flags);
        for i in 0..3 {
            self.targets[i] = if flags[i] { TARGET_GONE } else { TARGETS[i] };
        }
        Ok(())
    }

    /// One step: the reward is computed on the pre-step state, then `action` is applied for 5 substeps.
    /// `x_velocity` of the returned [`Step`] is the ball's Δx/dt (of xpos).
    ///
    /// # Panics
    /// If `action` does not have 2 entries.
    pub fn step(&mut self, action: &[f64]) -> Step {
        assert_eq!(action.len(), Self::ACTION_DIM, "point maze: action has the wrong length");
        let x_before = self.ball_xpos()[0];
        let sq: f64 = action.iter().map(|a| a * a).sum();
        let reward = self.discover() - ACTION_COST * sq;
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..FRAME_SKIP {
            self.data.step();
        }
        self.steps += 1;
        let x_velocity = (self.ball_xpos()[0] - x_before) / self.dt();
        Step { obs: self.obs(), reward, terminated: false, truncated: self.steps >= self.max_steps, x_velocity }
    }
}
