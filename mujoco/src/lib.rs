//! MuJoCo tasks for edirl (optional crate, outside the main workspace).
//!
//! - [`Task`]: Hopper, HalfCheetah, Swimmer, Ant, on the gymnasium 1.4.0 (v5) model XMLs vendored in `assets/`.
//! - [`design`]: the published designs (`reference-env-sets/<task>/{demo,test}.json`) and their application to a
//!   compiled model.
//! - [`env::MujocoEnv`]: `reset(seed)` / `step(action)` with gymnasium v5 conventions.
//! - [`cli`]: the `expert train` / `expert rollouts` commands, shared by `edirl-mujoco` and `edirl expert`.
//!
//! Needs MuJoCo 3.17.0 exactly (mujoco-rs 7.0.0 checks it at run time): run `scripts/setup-mujoco.sh` first.

pub mod cli;
pub mod design;
pub mod env;
pub mod learn;
pub mod pointmaze;
mod rng;

use std::path::PathBuf;

pub use design::{parse_design_file, parse_design_str, Design, DesignError, NamedDesign};
pub use env::{EnvOptions, MujocoEnv, Step};
pub use mujoco_rs;

/// The MuJoCo tasks of the paper's continuous experiments that this crate implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Task {
    Hopper,
    HalfCheetah,
    Swimmer,
    Ant,
}

impl Task {
    pub const ALL: [Task; 4] = [Task::Hopper, Task::HalfCheetah, Task::Swimmer, Task::Ant];

    /// The folder name under `reference-env-sets/`.
    pub fn name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::HalfCheetah => "halfcheetah",
            Task::Swimmer => "swimmer",
            Task::Ant => "ant",
        }
    }

    pub fn from_name(s: &str) -> Option<Task> {
        Task::ALL.into_iter().find(|t| t.name() == s || t.xml_name() == s)
    }

    /// The model file name in `assets/` (without `.xml`).
    pub fn xml_name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::HalfCheetah => "half_cheetah",
            Task::Swimmer => "swimmer",
            Task::Ant => "ant",
        }
    }

    /// The vendored model file.
    pub fn xml_path(self) -> PathBuf {
        assets_dir().join(format!("{}.xml", self.xml_name()))
    }

    /// gymnasium v5 frame skip (dt = timestep * frame_skip: .008, .05, .04, .05).
    pub fn frame_skip(self) -> usize {
        match self {
            Task::Hopper | Task::Swimmer => 4,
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

/// Loads the task's compiled model with a design applied.
pub fn load_model(task: Task, design: &Design) -> Result<mujoco_rs::prelude::MjModel, String> {
    let path = task.xml_path();
    let mut model = mujoco_rs::prelude::MjModel::from_xml(&path)
        .map_err(|e| format!("{}: cannot load model: {e:?}", path.display()))?;
    design.apply(task, &mut model)?;
    Ok(model)
}
