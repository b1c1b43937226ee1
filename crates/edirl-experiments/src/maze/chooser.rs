//! The environment chooser over obstacle mazes: ED (extended VI and random candidates, scored exactly), DR, fixed.

use super::*;
use edirl_design::Scored;
use rand::Rng;

/// Environment design over obstacle mazes (ED), domain randomisation (DR), the fixed base maze, or the most
/// informative of random candidate mazes (information gain).
pub struct MazeChooser {
    pub base: MazeLayout,
    pub method: Chooser,
    pub cfg: MazeConfig,
    /// Extended VI's and the regret solver's settings (from `cfg` unless set otherwise, as a session does).
    pub evi: EviOptions,
    structure: Option<MazeStructure>,
    /// The mazes scored in the last ED round, with their regrets (information gains for `Info`; for reports).
    pub last_scores: Vec<(EnvId, f64)>,
}

impl MazeChooser {
    pub fn new(base: MazeLayout, method: Chooser, cfg: MazeConfig) -> Self {
        let structure =
            (method == Chooser::Ed && cfg.design != DesignMode::Candidates).then(|| maze_structure(&base, cfg.slip));
        MazeChooser { base, method, evi: cfg.evi_options(), cfg, structure, last_scores: Vec::new() }
    }
}

impl MazeChooser {
    /// `cfg.candidates` random start-protected mazes at the configured densities (none without densities).
    fn random_candidates(&self, rng: &mut rand_chacha::ChaCha8Rng) -> Vec<MazeLayout> {
        let ds = &self.cfg.densities;
        if ds.is_empty() {
            return Vec::new();
        }
        (0..self.cfg.candidates).map(|i| self.base.random_start_protected(ds[i % ds.len()], rng)).collect()
    }

    /// The best of the distinct mazes of `pool` (the base first, so it is never empty) by `score`, with its
    /// score; every score is kept in `last_scores`. No filter on goal reachability: that would use the reward the
    /// learner is inferring.
    fn pick(
        &mut self,
        mut pool: Vec<MazeLayout>,
        score: impl FnOnce(&[(EnvId, &Transitions)]) -> (Vec<Scored>, usize),
    ) -> (EnvId, Transitions, f64) {
        let mut seen = BTreeSet::new();
        pool.retain(|m| seen.insert(m.obstacles()));
        let slip = self.cfg.slip;
        let ts: Vec<(EnvId, Transitions)> =
            pool.iter().map(|m| (maze_id(&self.base, m), m.transitions(slip))).collect();
        let refs: Vec<(EnvId, &Transitions)> = ts.iter().map(|(id, t)| (id.clone(), t)).collect();
        let (scored, best) = score(&refs);
        self.last_scores = scored.iter().map(|sc| (sc.id.clone(), sc.regret)).collect();
        let value = scored[best].regret;
        let (id, t) = ts.into_iter().nth(best).expect("best is an index of the pool");
        (id, t, value)
    }
}

impl EnvironmentChooser for MazeChooser {
    fn choose(
        &mut self,
        _round: usize,
        belief: &Belief,
        gamma: f64,
        initial: &[f64],
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<Choice, String> {
        let maze = match self.method {
            Chooser::Fixed => self.base.clone(),
            Chooser::Dr => self.base.random_obstacles(self.cfg.dr_density, rng),
            Chooser::Info => {
                // The base and random start-protected mazes, as ED's candidates, scored by information gain.
                let mut pool = vec![self.base.clone()];
                pool.extend(self.random_candidates(rng));
                let crit = InfoCriterion {
                    opts: self.cfg.info.resolved(self.cfg.trajectories_per_round, self.cfg.horizon),
                    beta: self.cfg.birl_beta,
                };
                let seed = rng.random();
                let (id, t, _) = self.pick(pool, |refs| score_information(refs, belief, gamma, initial, &crit, seed));
                // The designer computes the chosen maze's regret (for the records), as for DR.
                return Ok(Choice { env: id, transitions: Arc::new(t), regret: None });
            }
            Chooser::Ed => {
                let mut pool: Vec<MazeLayout> = vec![self.base.clone()];
                if let Some(st) = &self.structure {
                    let res = extended_value_iteration(&st.set, belief, gamma, initial, self.evi);
                    pool.extend(st.to_mazes(&self.base, &res.choice));
                    // The relaxation's regret is not the maze's: keep extended VI's own choice's mazes too, so
                    // polishing can only add candidates.
                    if let Some(p) = &res.polish {
                        pool.extend(st.to_mazes(&self.base, &p.start));
                    }
                }
                if self.cfg.design != DesignMode::Evi {
                    pool.extend(self.random_candidates(rng));
                }
                let regret = self.evi.regret;
                let (id, t, r) = self.pick(pool, |refs| score_candidates(refs, belief, gamma, initial, regret, &()));
                return Ok(Choice { env: id, transitions: Arc::new(t), regret: Some(r) });
            }
        };
        Ok(Choice {
            env: maze_id(&self.base, &maze),
            transitions: Arc::new(maze.transitions(self.cfg.slip)),
            regret: None,
        })
    }

    fn resolve(&self, id: &EnvId) -> Result<Arc<Transitions>, String> {
        Ok(Arc::new(parse_maze_id(&self.base, id)?.transitions(self.cfg.slip)))
    }
}
