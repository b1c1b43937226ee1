//! The environment chooser over obstacle mazes: ED (extended VI and random candidates, scored exactly), DR, fixed.

use super::*;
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
                let mut pool: Vec<MazeLayout> = vec![self.base.clone()];
                for i in 0..self.cfg.candidates {
                    let d = self.cfg.densities[i % self.cfg.densities.len()];
                    pool.push(self.base.random_start_protected(d, rng));
                }
                let mut seen = BTreeSet::new();
                pool.retain(|m| seen.insert(m.obstacles()));
                let slip = self.cfg.slip;
                let ts: Vec<(EnvId, Transitions)> =
                    pool.iter().map(|m| (maze_id(&self.base, m), m.transitions(slip))).collect();
                let refs: Vec<(EnvId, &Transitions)> = ts.iter().map(|(id, t)| (id.clone(), t)).collect();
                let crit = InfoCriterion {
                    opts: self.cfg.info.resolved(self.cfg.trajectories_per_round, self.cfg.horizon),
                    beta: self.cfg.birl_beta,
                };
                let (scored, best) = score_information(&refs, belief, gamma, initial, &crit, rng.random());
                self.last_scores = scored.iter().map(|sc| (sc.id.clone(), sc.regret)).collect();
                let (id, t) = ts.into_iter().nth(best).expect("best is an index of the pool");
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
                if self.cfg.design != DesignMode::Evi && !self.cfg.densities.is_empty() {
                    for i in 0..self.cfg.candidates {
                        let d = self.cfg.densities[i % self.cfg.densities.len()];
                        pool.push(self.base.random_start_protected(d, rng));
                    }
                }
                // Distinct mazes (the base first, so it is never empty). No filter on goal reachability: that
                // would use the reward the learner is inferring.
                let mut seen = BTreeSet::new();
                pool.retain(|m| seen.insert(m.obstacles()));
                let slip = self.cfg.slip;
                let ts: Vec<(EnvId, Transitions)> =
                    pool.iter().map(|m| (maze_id(&self.base, m), m.transitions(slip))).collect();
                let refs: Vec<(EnvId, &Transitions)> = ts.iter().map(|(id, t)| (id.clone(), t)).collect();
                let (scored, best) = score_candidates(&refs, belief, gamma, initial, self.evi.regret, &());
                self.last_scores = scored.iter().map(|sc| (sc.id.clone(), sc.regret)).collect();
                let (id, t) = ts.into_iter().nth(best).expect("best is an index of the pool");
                return Ok(Choice { env: id, transitions: Arc::new(t), regret: Some(scored[best].regret) });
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
