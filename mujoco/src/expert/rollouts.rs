//! `expert rollouts`: exactly N episodes of a saved policy as JSON Lines, optionally also as `imitation`'s .npz.

use std::path::Path;

use super::task::{parse_design, parse_maze_design, ExpertTask};
use crate::learn::{LearnEnv, MazeLearnEnv};
use crate::EnvOptions;
use edirl_learn::{trajectory, ActionSpace, Env, GaussianPolicy};
use rand_chacha::ChaCha8Rng;

/// The arguments of `expert rollouts` once parsed (all but the environment).
struct RolloutJob<'a> {
    task: ExpertTask,
    design_spec: &'a str,
    policy_path: &'a Path,
    policy: GaussianPolicy,
    n: usize,
    out: &'a Path,
    npz: Option<&'a Path>,
    stochastic: bool,
    seed: u64,
}

#[allow(clippy::too_many_arguments)]
pub(super) fn rollouts(
    policy_path: &Path,
    task: &str,
    design_spec: &str,
    n: usize,
    out: &Path,
    npz: Option<&Path>,
    stochastic: bool,
    seed: u64,
) -> Result<(), String> {
    let task = ExpertTask::parse(task)?;
    enum AnyEnv {
        Mujoco(LearnEnv),
        Maze(MazeLearnEnv),
    }
    let env = match task {
        ExpertTask::Mujoco(t) => {
            let design = parse_design(t, design_spec)?;
            AnyEnv::Mujoco(LearnEnv::new(t, &design, EnvOptions::default()).map_err(|e| format!("--design: {e}"))?)
        }
        ExpertTask::Maze => {
            let design = parse_maze_design(design_spec)?;
            AnyEnv::Maze(MazeLearnEnv::new(&design).map_err(|e| format!("--design: {e}"))?)
        }
    };
    if !policy_path.is_file() {
        return Err(format!("--policy: {}: no such file", policy_path.display()));
    }
    let policy =
        GaussianPolicy::load_json(policy_path).map_err(|e| format!("--policy: {}: {e}", policy_path.display()))?;
    let job = RolloutJob { task, design_spec, policy_path, policy, n, out, npz, stochastic, seed };
    match env {
        AnyEnv::Mujoco(mut env) => rollouts_on(&job, &mut env),
        AnyEnv::Maze(mut env) => rollouts_on(&job, &mut env),
    }
}

fn rollouts_on<E: Env>(job: &RolloutJob, env: &mut E) -> Result<(), String> {
    let RolloutJob { task, design_spec, policy_path, ref policy, n, out, npz, stochastic, seed } = *job;
    let space: ActionSpace = env.action_space();
    if policy.obs_dim() != env.obs_dim() || policy.action_dim() != space.dim() {
        return Err(format!(
            "--policy: {}: obs/action dims {}/{} do not match {} ({}/{})",
            policy_path.display(),
            policy.obs_dim(),
            policy.action_dim(),
            task.name(),
            env.obs_dim(),
            space.dim()
        ));
    }
    let mut rng = seeded_rng(seed);
    let episodes = trajectory::rollouts(env, policy, n, seed, task.name(), design_spec, stochastic.then_some(&mut rng));
    trajectory::write_jsonl(out, &episodes).map_err(|e| format!("--out: {e}"))?;
    if let Some(npz) = npz {
        trajectory::write_npz(npz, &episodes).map_err(|e| format!("--npz: {}: {e}", npz.display()))?;
    }
    Ok(())
}

fn seeded_rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    ChaCha8Rng::seed_from_u64(seed)
}
