//! The likelihood of demonstrations from several environments (paper equation (3)):
//! `log P(D | r) = sum_i sum_{(s,a) in tau_i} log pi^softmax_{r, T_i}(a | s)`, computed in log space.
//!
//! Demonstrations are grouped by environment and reduced to counts `n_T(s, a)`, so the cost per evaluation is
//! one value-iteration solve per *distinct* environment plus `O(visited states x A)` terms. The reward term
//! `r(s)` of `Q(s, a) = r(s) + gamma T(s,a).V` is the same for every action and cancels in the softmax, so only
//! `gamma T(s,a).V` is formed.

use crate::trajectory::Trajectory;
use edirl_envset::EnvId;
use edirl_mdp::{value_iteration, Transitions, ViOptions};
use std::collections::BTreeMap;
use std::sync::Arc;

/// The evidence from one environment: which states were visited and how often each action was taken there.
#[derive(Debug, Clone)]
pub struct EnvEvidence {
    pub id: EnvId,
    pub transitions: Arc<Transitions>,
    /// Visited states, ascending.
    pub visited: Vec<usize>,
    /// `counts[i * A + a]`: how often action `a` was taken in `visited[i]`.
    pub counts: Vec<f64>,
    pub n_steps: usize,
}

/// The multi-environment likelihood.
#[derive(Debug, Clone)]
pub struct Likelihood {
    pub envs: Vec<EnvEvidence>,
    pub gamma: f64,
    pub n_states: usize,
    pub n_actions: usize,
}

impl Likelihood {
    /// Group `trajectories` by environment. `resolve` maps an id to its transition function; environments appear
    /// in order of first appearance. Errors name the trajectory and the step.
    pub fn new(
        gamma: f64,
        n_states: usize,
        n_actions: usize,
        trajectories: &[Trajectory],
        mut resolve: impl FnMut(&EnvId) -> Result<Arc<Transitions>, String>,
    ) -> Result<Self, String> {
        let mut order: Vec<EnvId> = Vec::new();
        let mut per_env: BTreeMap<EnvId, BTreeMap<(usize, usize), usize>> = BTreeMap::new();
        for (i, tr) in trajectories.iter().enumerate() {
            tr.validate(n_states, n_actions).map_err(|e| format!("trajectory {i}: {e}"))?;
            if !per_env.contains_key(&tr.env) {
                order.push(tr.env.clone());
            }
            let m = per_env.entry(tr.env.clone()).or_default();
            for &(s, a) in &tr.steps {
                *m.entry((s, a)).or_insert(0) += 1;
            }
        }
        let mut envs = Vec::with_capacity(order.len());
        for id in order {
            let t = resolve(&id).map_err(|e| format!("environment `{id}`: {e}"))?;
            if t.n_states() != n_states || t.n_actions() != n_actions {
                return Err(format!(
                    "environment `{id}` has {}x{} states x actions, expected {n_states}x{n_actions}",
                    t.n_states(),
                    t.n_actions()
                ));
            }
            let m = &per_env[&id];
            let mut visited: Vec<usize> = m.keys().map(|k| k.0).collect();
            visited.dedup();
            let mut counts = vec![0.0; visited.len() * n_actions];
            let mut n_steps = 0;
            for (&(s, a), &c) in m {
                let i = visited.binary_search(&s).expect("visited state");
                counts[i * n_actions + a] += c as f64;
                n_steps += c;
            }
            envs.push(EnvEvidence { id, transitions: t, visited, counts, n_steps });
        }
        Ok(Likelihood { envs, gamma, n_states, n_actions })
    }

    /// The states whose reward can change the likelihood: those reachable (with positive probability, in any
    /// number of steps, in some environment) from a state visited there. `Q(s, a)` at a visited `s` depends only
    /// on the values of its successors, and each environment's values on this closed set only on the rewards in
    /// it, so the likelihood does not depend on the other coordinates at all, and adding the same constant to
    /// every coordinate of the set changes no action's probability (`Q` shifts by `c / (1 - gamma)` for every
    /// action).
    pub fn relevant_states(&self) -> Vec<bool> {
        let mut relevant = vec![false; self.n_states];
        for e in 0..self.envs.len() {
            self.closed_states(e).into_iter().for_each(|s| relevant[s] = true);
        }
        relevant
    }

    /// The states reachable (with positive probability, in any number of steps) from a state visited in
    /// environment `e`, ascending: a set closed under its transitions, and the only states whose values that
    /// environment's likelihood reads (so value iteration may sweep only them, `value_iteration_within`).
    pub fn closed_states(&self, e: usize) -> Vec<usize> {
        let env = &self.envs[e];
        env.transitions.reachable_from(env.visited.iter().copied())
    }

    /// Add the gradient of environment `e`'s log-likelihood with respect to the reward to `grad`, given that
    /// environment's optimal values `v` and continuation values `qv`. `Q(s, a) = r(s) + gamma T(s,a).V*` with
    /// `V* = (I - gamma P_pi)^-1 r` for the greedy policy `pi` (almost everywhere), so the gradient is
    /// `(I - gamma P_pi)^-T g` with `g = sum_{s,a} beta (n(s,a) - n(s) p(a|s)) gamma T(s,a)`, solved by
    /// iterating `x = g + gamma P_pi^T x`. No kernel uses it yet (an HMC prototype did not pay at equal time,
    /// `docs/benchmarks.md`); it is kept for gradient-based moves.
    pub fn add_gradient(&self, e: usize, v: &[f64], qv: &[f64], beta: f64, grad: &mut [f64]) {
        let env = &self.envs[e];
        let (ns, na) = (self.n_states, self.n_actions);
        let t = &env.transitions;
        let mut g = vec![0.0; ns];
        for (i, &s) in env.visited.iter().enumerate() {
            let c = &env.counts[i * na..(i + 1) * na];
            let n: f64 = c.iter().sum();
            let row = &qv[i * na..(i + 1) * na];
            let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = row.iter().map(|&x| (beta * (x - m)).exp()).sum();
            for a in 0..na {
                let w = beta * (c[a] - n * (beta * (row[a] - m)).exp() / z) * self.gamma;
                if w != 0.0 {
                    for (j, p) in t.row(s, a).iter() {
                        g[j] += w * p;
                    }
                }
            }
        }
        let policy: Vec<usize> = (0..ns)
            .map(|s| {
                (0..na)
                    .map(|a| (a, t.expect(s, a, v)))
                    .fold((0, f64::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b })
                    .0
            })
            .collect();
        let rows: Vec<Vec<(usize, f64)>> = (0..ns).map(|s| t.row(s, policy[s]).entries()).collect();
        let scale = g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let mut x = g.clone();
        let mut next = vec![0.0; ns];
        for _ in 0..2000 {
            next.copy_from_slice(&g);
            for (s, row) in rows.iter().enumerate() {
                for &(j, p) in row {
                    next[j] += self.gamma * p * x[s];
                }
            }
            let d = next.iter().zip(&x).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            std::mem::swap(&mut x, &mut next);
            if d <= 1e-12 * scale.max(1e-300) {
                break;
            }
        }
        grad.iter_mut().zip(&x).for_each(|(o, y)| *o += y);
    }

    /// Total number of observed `(s, a)` pairs.
    pub fn n_steps(&self) -> usize {
        self.envs.iter().map(|e| e.n_steps).sum()
    }

    /// `gamma T(s,a).V` at the visited states of environment `e`, written into `qv` (`[i * A + a]`).
    pub fn continuation_values(&self, e: usize, v: &[f64], qv: &mut Vec<f64>) {
        let env = &self.envs[e];
        let na = self.n_actions;
        qv.clear();
        for &s in &env.visited {
            for a in 0..na {
                qv.push(self.gamma * env.transitions.expect(s, a, v));
            }
        }
    }

    /// [`Likelihood::continuation_values`] from precomputed products `products[s * A + a] = T(s,a).V` at every
    /// state (e.g. [`edirl_mdp::PolicySolver::products`]), without recomputing them.
    pub fn continuation_values_from_products(&self, e: usize, products: &[f64], qv: &mut Vec<f64>) {
        let env = &self.envs[e];
        let na = self.n_actions;
        qv.clear();
        for &s in &env.visited {
            qv.extend(products[s * na..(s + 1) * na].iter().map(|&p| self.gamma * p));
        }
    }

    /// `sum n(s,a) [beta q(s,a) - logsumexp_b beta q(s,b)]` for environment `e`, from continuation values.
    pub fn env_log_likelihood(&self, e: usize, qv: &[f64], beta: f64) -> f64 {
        log_likelihood_from_q(&self.envs[e].counts, qv, self.n_actions, beta)
    }

    /// The full log-likelihood of `reward`, solving every environment from scratch (used by tests and tools;
    /// the sampler warm-starts instead).
    pub fn log_likelihood(&self, reward: &[f64], beta: f64, vi: ViOptions) -> f64 {
        let mut total = 0.0;
        let mut qv = Vec::new();
        for e in 0..self.envs.len() {
            let mut v = vec![0.0; self.n_states];
            value_iteration(&self.envs[e].transitions, reward, self.gamma, vi, &mut v);
            self.continuation_values(e, &v, &mut qv);
            total += self.env_log_likelihood(e, &qv, beta);
        }
        total
    }
}

/// Log-likelihood of action counts under a Boltzmann policy over `q` rows, stable for any `beta`.
pub fn log_likelihood_from_q(counts: &[f64], q: &[f64], n_actions: usize, beta: f64) -> f64 {
    let mut total = 0.0;
    for (c, row) in counts.chunks_exact(n_actions).zip(q.chunks_exact(n_actions)) {
        let n: f64 = c.iter().sum();
        if n == 0.0 {
            continue;
        }
        let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let lse = row.iter().map(|&x| (beta * (x - m)).exp()).sum::<f64>().ln();
        for (&ci, &x) in c.iter().zip(row) {
            if ci != 0.0 {
                total += ci * (beta * (x - m) - lse);
            }
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use edirl_mdp::{log_boltzmann_policy, q_values, solve};

    #[test]
    fn matches_direct_product_of_softmax_probabilities() {
        // 3-state chain, actions: 0 right, 1 stay.
        let t = Arc::new(Transitions::deterministic(3, 2, &[1, 0, 2, 1, 2, 2]).unwrap());
        let r = [0.0, 0.2, 1.0];
        let trajs = vec![
            Trajectory { env: EnvId("a".into()), steps: vec![(0, 0), (1, 0), (2, 1)], end: None },
            Trajectory { env: EnvId("a".into()), steps: vec![(0, 1), (0, 0)], end: None },
        ];
        let lik = Likelihood::new(0.9, 3, 2, &trajs, |_| Ok(t.clone())).unwrap();
        assert_eq!(lik.envs.len(), 1);
        assert_eq!(lik.n_steps(), 5);
        let sol = solve(&t, &r, 0.9, ViOptions::with_tol(1e-12));
        let q = q_values(&t, &r, 0.9, &sol.values);
        let lp = log_boltzmann_policy(&q, 2, 5.0);
        let direct: f64 = trajs.iter().flat_map(|tr| tr.steps.iter()).map(|&(s, a)| lp[s * 2 + a]).sum();
        let ours = lik.log_likelihood(&r, 5.0, ViOptions::with_tol(1e-12));
        assert!((direct - ours).abs() < 1e-9, "{direct} vs {ours}");
    }

    #[test]
    fn relevant_states_are_those_the_likelihood_depends_on() {
        // 0 -> 1 -> 2 (absorbing) on action 0, stay on action 1; state 3 is isolated; state 4 leads into 0 but is
        // never visited.
        let t = Arc::new(Transitions::deterministic(5, 2, &[1, 0, 2, 1, 2, 2, 3, 3, 0, 4]).unwrap());
        let trajs = vec![Trajectory { env: EnvId("a".into()), steps: vec![(0, 0), (1, 1), (1, 0)], end: None }];
        let lik = Likelihood::new(0.9, 5, 2, &trajs, |_| Ok(t.clone())).unwrap();
        assert_eq!(lik.relevant_states(), [true, true, true, false, false]);
        let vi = ViOptions::with_tol(1e-13);
        let r = [0.1, 0.4, 0.8, 0.3, 0.6];
        let ll = lik.log_likelihood(&r, 5.0, vi);
        let close = |x: f64| (x - ll).abs() < 1e-9;
        assert!(close(lik.log_likelihood(&[0.1, 0.4, 0.8, 0.9, 0.0], 5.0, vi)));
        assert!(close(lik.log_likelihood(&[0.25, 0.55, 0.95, 0.3, 0.6], 5.0, vi)));
        // Shifting only part of the relevant set does change it.
        assert!(!close(lik.log_likelihood(&[0.25, 0.55, 0.8, 0.3, 0.6], 5.0, vi)));
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let ns = 3;
        let mut probs = vec![0.0; ns * 2 * ns];
        for s in 0..ns {
            for j in 0..ns {
                probs[(s * 2) * ns + j] = if j == (s + 1) % ns { 0.7 } else { 0.15 };
                probs[(s * 2 + 1) * ns + j] = if j == s { 0.6 } else { 0.2 };
            }
        }
        let t = Arc::new(Transitions::dense(ns, 2, probs).unwrap());
        let trajs = vec![Trajectory { env: EnvId("a".into()), steps: vec![(0, 0), (1, 1), (1, 0), (2, 1)], end: None }];
        let lik = Likelihood::new(0.9, ns, 2, &trajs, |_| Ok(t.clone())).unwrap();
        let vi = ViOptions::with_tol(1e-14);
        let r = [0.2, 0.5, 0.9];
        let mut v = vec![0.0; ns];
        value_iteration(&t, &r, 0.9, vi, &mut v);
        let mut qv = Vec::new();
        lik.continuation_values(0, &v, &mut qv);
        let mut g = vec![0.0; ns];
        lik.add_gradient(0, &v, &qv, 5.0, &mut g);
        for k in 0..ns {
            let h = 1e-5;
            let (mut up, mut dn) = (r, r);
            up[k] += h;
            dn[k] -= h;
            let fd = (lik.log_likelihood(&up, 5.0, vi) - lik.log_likelihood(&dn, 5.0, vi)) / (2.0 * h);
            assert!((fd - g[k]).abs() < 1e-5 * fd.abs().max(1.0), "state {k}: {} vs {fd}", g[k]);
        }
        // The likelihood is constant along (1, 1, 1).
        assert!(g.iter().sum::<f64>().abs() < 1e-8, "{g:?}");
    }

    #[test]
    fn unknown_environment_is_an_error() {
        let trajs = vec![Trajectory { env: EnvId("zz".into()), steps: vec![(0, 0)], end: None }];
        let e = Likelihood::new(0.9, 1, 1, &trajs, |id| Err(format!("unknown id {id}"))).unwrap_err();
        assert!(e.contains("zz"));
    }

    #[test]
    fn extreme_beta_is_finite() {
        let ll = log_likelihood_from_q(&[1.0, 0.0], &[0.0, 1.0], 2, 1e6);
        assert!(ll.is_finite() && ll < -1e5);
        assert_eq!(log_likelihood_from_q(&[0.0, 2.0], &[0.0, 1.0], 2, 1e6), 0.0);
    }
}
