//! Inference about a state-only reward from demonstrations recorded in several environments.
//!
//! * [`expert`]: a simulated Boltzmann-rational expert (the paper's model of the human).
//! * [`trajectory`]: demonstrations tagged with their environment's id, and their JSON Lines format.
//! * [`likelihood`]: the multi-environment likelihood of the paper's equation (3), in log space.
//! * [`prior`]: priors over rewards and the Metropolis-Hastings proposals that go with them.
//! * [`mcmc`]: the sampler (several chains in parallel, burn-in adaptation, thinning).
//! * [`diagnostics`]: split R-hat and effective sample size, plain and rank-normalised (Vehtari et al. 2021).
//! * [`posterior`]: the empirical belief `P̂` (reward samples) and its summary.

pub mod diagnostics;
pub mod expert;
pub mod likelihood;
pub mod mcmc;
pub mod posterior;
pub mod prior;
pub mod progress;
pub mod seed;
pub mod trajectory;

pub use expert::BoltzmannExpert;
pub use likelihood::Likelihood;
pub use mcmc::{run_birl, BetaInference, BirlConfig, BirlError};
pub use posterior::{Belief, PosteriorSummary};
pub use prior::{Boundary, MoveKind, Prior, Proposal};
pub use progress::Progress;
pub use trajectory::{read_trajectories, write_trajectories, Trajectory};
