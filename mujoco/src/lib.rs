//! MuJoCo tasks for edirl (optional crate, outside the main workspace).
//!
//! - [`Task`]: Hopper, HalfCheetah, Swimmer, Ant, Walker2d, on the gymnasium 1.4.0 (v5) model XMLs vendored in
//!   `assets/`.
//! - [`pointmaze`]: the continuous point-mass maze (the paper's Section 6.2), on MuJoCo as well.
//! - [`design`]: the published designs (`reference-env-sets/<task>/{demo,test}.json`) and their application to a
//!   compiled model.
//! - [`env::MujocoEnv`]: `reset(seed)` / `step(action)` with gymnasium v5 conventions.
//! - [`builtin_xml`] / [`load_builtin_model`]: the model XMLs compiled in, for programs without `assets/` (the
//!   Python extension, `python/`, which builds its environments with [`MujocoEnv::from_model`]).
//! - [`cli`]: the `expert train` / `expert rollouts` commands, shared by `edirl-mujoco` and `edirl expert`.
//!
//! Needs MuJoCo 3.17.0 exactly (mujoco-rs 7.0.0 checks it at run time): run `scripts/setup-mujoco.sh` first.

pub mod airl_cli;
pub mod cli;
pub mod continuous;
pub mod design;
pub mod env;
pub mod eval_cli;
mod expert;
pub mod learn;
pub mod pointmaze;
pub mod ray;
pub mod rime_cli;
mod rng;
mod snapshot;
pub mod train_run;

use std::path::PathBuf;

pub use design::{parse_design_file, parse_design_str, Design, DesignError, NamedDesign};
pub use env::{EnvOptions, MujocoEnv, Step};
pub use mujoco_rs;

/// The MuJoCo tasks of the paper's continuous experiments that this crate implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Task {
    /// Hopper-v5 (`hopper.xml`).
    Hopper,
    /// HalfCheetah-v5 (`half_cheetah.xml`).
    HalfCheetah,
    /// Swimmer-v5 (`swimmer.xml`).
    Swimmer,
    /// Ant-v5 (`ant.xml`).
    Ant,
    /// Walker2d-v5 (model `walker2d_v5.xml`; see [`EnvOptions::reference_walker_model`] for the reference's).
    Walker2d,
}

impl Task {
    /// Every task, in the order of the reference notes' tables.
    pub const ALL: [Task; 5] = [Task::Hopper, Task::HalfCheetah, Task::Swimmer, Task::Ant, Task::Walker2d];

    /// The folder name under `reference-env-sets/`.
    pub fn name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::HalfCheetah => "halfcheetah",
            Task::Swimmer => "swimmer",
            Task::Ant => "ant",
            Task::Walker2d => "walker",
        }
    }

    /// The task of a folder name ([`Self::name`]), a model name ([`Self::xml_name`]) or `walker2d`.
    pub fn from_name(s: &str) -> Option<Task> {
        if s == "walker2d" {
            return Some(Task::Walker2d);
        }
        Task::ALL.into_iter().find(|t| t.name() == s || t.xml_name() == s)
    }

    /// The model file name in `assets/` (without `.xml`): the one gymnasium 1.4.0's v5 environment loads by
    /// default (for Walker2d-v5 that is `walker2d_v5`, whose feet both have friction 1.9; `walker2d.xml`, also
    /// vendored, is the v2-v4 model with a right foot of friction 0.9, see [`EnvOptions::reference_walker_model`]).
    pub fn xml_name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::HalfCheetah => "half_cheetah",
            Task::Swimmer => "swimmer",
            Task::Ant => "ant",
            Task::Walker2d => "walker2d_v5",
        }
    }

    /// The vendored model file.
    pub fn xml_path(self) -> PathBuf {
        assets_dir().join(format!("{}.xml", self.xml_name()))
    }

    /// gymnasium v5 frame skip (dt = timestep * frame_skip: .008, .05, .04, .05, .008).
    pub fn frame_skip(self) -> usize {
        match self {
            Task::Hopper | Task::Swimmer | Task::Walker2d => 4,
            Task::HalfCheetah | Task::Ant => 5,
        }
    }

    /// Reads a design file of this task.
    pub fn parse_designs(self, path: &std::path::Path) -> Result<Vec<NamedDesign>, DesignError> {
        parse_design_file(self, path)
    }
}

/// `assets/` of this crate (override with `EDIRL_MUJOCO_ASSETS`).
pub fn assets_dir() -> PathBuf {
    std::env::var_os("EDIRL_MUJOCO_ASSETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets"))
}

/// `reference-env-sets/`: `EDIRL_REFERENCE_ENV_SETS` if set, else `../../shared/data/reference-env-sets` relative to
/// this crate (the layout of the work tree and of CI's clone, which has `shared/` beside the repository).
pub fn reference_env_sets_dir() -> PathBuf {
    std::env::var_os("EDIRL_REFERENCE_ENV_SETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/reference-env-sets"))
}

/// The task's model XML as compiled into this crate (the same bytes as [`Task::xml_path`]'s file), so programs
/// that do not ship `assets/` (the Python extension) can build the model.
pub fn builtin_xml(task: Task) -> &'static str {
    match task {
        Task::Hopper => include_str!("../assets/hopper.xml"),
        Task::HalfCheetah => include_str!("../assets/half_cheetah.xml"),
        Task::Swimmer => include_str!("../assets/swimmer.xml"),
        Task::Ant => include_str!("../assets/ant.xml"),
        Task::Walker2d => include_str!("../assets/walker2d_v5.xml"),
    }
}

/// Loads the task's model from [`builtin_xml`] with a design applied (no file access; the models are standalone).
pub fn load_builtin_model(task: Task, design: &Design) -> Result<mujoco_rs::prelude::MjModel, String> {
    install_warning_handler();
    let mut model = mujoco_rs::prelude::MjModel::from_xml_string(builtin_xml(task))
        .map_err(|e| format!("{}: cannot load the built-in model: {e:?}", task.xml_name()))?;
    design.apply(task, &mut model)?;
    Ok(model)
}

/// Loads the task's compiled model with a design applied.
pub fn load_model(task: Task, design: &Design) -> Result<mujoco_rs::prelude::MjModel, String> {
    load_model_from(task, &task.xml_path(), design)
}

/// Loads a model file of `task` (e.g. another version of its XML) with a design applied.
pub fn load_model_from(
    task: Task,
    path: &std::path::Path,
    design: &Design,
) -> Result<mujoco_rs::prelude::MjModel, String> {
    install_warning_handler();
    let mut model = mujoco_rs::prelude::MjModel::from_xml(path)
        .map_err(|e| format!("{}: cannot load model: {e:?}", path.display()))?;
    design.apply(task, &mut model)?;
    Ok(model)
}

/// MuJoCo's default warning handler prints each warning and appends it to `MUJOCO_LOG.TXT` in the working
/// directory, so every `edirl expert` run left that file behind. This one drops the known-harmless deprecation
/// notice for `settotalmass` (gymnasium's half_cheetah.xml uses the attribute; MuJoCo 3.17 still honours it) and
/// prints any other warning as one line on stderr. Installed once, before the first model is compiled.
pub(crate) fn install_warning_handler() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: MuJoCo reads this hook when it emits a warning; it is written once, before any model is
        // compiled by this crate, and the handler is a plain `extern "C"` function that never unwinds.
        unsafe { mujoco_rs::mujoco_c::mju_user_warning = Some(on_mujoco_warning) };
    });
}

unsafe extern "C" fn on_mujoco_warning(msg: *const std::os::raw::c_char) {
    use std::io::Write;
    let text = if msg.is_null() {
        String::new()
    } else {
        // SAFETY: MuJoCo passes a NUL-terminated message that lives for the duration of the call.
        unsafe { std::ffi::CStr::from_ptr(msg) }.to_string_lossy().into_owned()
    };
    if !is_ignored_warning(&text) {
        let _ =
            writeln!(std::io::stderr(), "MuJoCo warning: {}", text.split_whitespace().collect::<Vec<_>>().join(" "));
    }
}

fn is_ignored_warning(text: &str) -> bool {
    text.contains("'settotalmass' is deprecated")
}
