//! Algorithm 1 of the paper (the learner-expert interaction), once, as a step-able engine.
//!
//! The engine owns the rounds, the random streams of each step ([`Stream`]), resuming from recorded rounds and
//! the checks on what an expert returns. What varies between the tabular and the continuous side sits behind
//! two small traits:
//!
//! * a [`Learner`] turns demonstrations from several environments into a belief over rewards (BIRL's posterior
//!   samples; AIRL's ensemble of point estimates);
//! * a [`Designer`] picks the next environment given the belief (maximin regret, domain randomisation, the fixed
//!   base environment).
//!
//! The expert is outside: [`Engine::propose`] says where to demonstrate, [`Engine::observe`] takes what came
//! back, whenever it comes (a simulated expert at once, a person through a web page hours later), and
//! [`Engine::close_round`] updates the belief and records the round. [`Engine::run`] is the loop for an expert
//! that answers at once. A person may also demonstrate before the first proposal or several times per proposal:
//! the belief always uses every demonstration observed.
//!
//! Determinism: the round-`k` design uses [`Stream::Design`]`(k)`, the update after round `k` uses
//! [`Stream::Inference`]`(k)`, the prior [`Stream::Prior`]; so an interrupted run resumed from its records, a
//! session fed the same demonstrations and an uninterrupted run make the same choices.

use crate::seed;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::Instant;

/// Every random stream of the loop, in one table: the tag under the loop's seed is `stream.tag()`. Reordering
/// or renaming a driver's methods never changes these (they are not derived from enum discriminants).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Draws from the prior: the belief of round 1's design.
    Prior,
    /// The design of round `k` (1-based).
    Design(usize),
    /// The update after round `k`'s demonstrations (0: demonstrations given before the first proposal).
    Inference(usize),
    /// A simulated expert's demonstrations in round `k` (under the expert's own seed).
    Expert(usize),
}

impl Stream {
    /// The tag under the loop's seed.
    pub fn tag(self) -> u64 {
        match self {
            Stream::Prior => 999,
            Stream::Design(k) => 1_000 + k as u64,
            Stream::Inference(k) => 2_000 + k as u64,
            Stream::Expert(k) => 3_000 + k as u64,
        }
    }

    /// The seed of this stream under `seed`.
    pub fn seed(self, seed: u64) -> u64 {
        seed::derive(seed, self.tag())
    }

    /// A generator for this stream under `seed`.
    pub fn rng(self, seed: u64) -> ChaCha8Rng {
        seed::rng(seed, self.tag())
    }
}

/// A reward learner: demonstrations from several environments -> a belief over the expert's reward.
pub trait Learner {
    /// What names an environment (an id in a set; a design key).
    type Env: Clone + PartialEq + fmt::Display;
    /// One demonstration, tagged with the environment it was recorded in.
    type Demo: Clone;
    /// What the designer reads (posterior samples; an ensemble of reward estimates).
    type Belief;
    /// What a round records of the belief (posterior mean and sd; the estimates' files).
    type Summary: Clone;

    /// The belief before any demonstration.
    fn prior(&mut self, rng: &mut ChaCha8Rng) -> Result<Self::Belief, String>;

    /// The environment a demonstration was recorded in.
    fn env_of<'a>(&self, demo: &'a Self::Demo) -> &'a Self::Env;

    /// Check one demonstration (states and actions in range, finite values, a known environment).
    fn check(&self, demo: &Self::Demo) -> Result<(), String>;

    /// The belief given every demonstration so far (in the order observed). `previous` is the summary of the
    /// last update, for learners that warm-start; `seed` is this update's stream.
    fn update(
        &mut self,
        data: &[Self::Demo],
        previous: Option<&Self::Summary>,
        seed: u64,
    ) -> Result<(Self::Belief, Self::Summary), String>;
}

/// The environment a [`Designer`] picked, with its score (the maximin Bayesian regret it was chosen for, when
/// the designer computed one).
#[derive(Debug, Clone, PartialEq)]
pub struct Design<E> {
    pub env: E,
    pub regret: Option<f64>,
}

/// Picks the next demonstration environment (Algorithm 1, line 5).
pub trait Designer<L: Learner> {
    /// Choose round `round`'s environment given the current belief; `rng` is this round's design stream.
    fn choose(&mut self, round: usize, belief: &L::Belief, rng: &mut ChaCha8Rng) -> Result<Design<L::Env>, String>;
}

/// Someone who demonstrates when asked: `n` demonstrations in `env` for round `round`.
pub trait Expert<E, D> {
    fn demonstrate(&mut self, round: usize, env: &E, n: usize) -> Result<Vec<D>, String>;
}

/// How many rounds and demonstrations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Schedule {
    pub rounds: usize,
    pub per_round: usize,
    /// Demonstrations asked for in round 1, if different.
    pub first_round: Option<usize>,
}

impl Schedule {
    /// Demonstrations asked for in round `round`.
    pub fn demos_in(&self, round: usize) -> usize {
        if round == 1 {
            self.first_round.unwrap_or(self.per_round)
        } else {
            self.per_round
        }
    }
}

/// What the engine asks of the expert.
#[derive(Debug, Clone, PartialEq)]
pub struct Proposal<E> {
    /// 1-based.
    pub round: usize,
    pub env: E,
    /// Maximin Bayesian regret of `env` under the belief it was chosen with, if computed.
    pub regret: Option<f64>,
    /// Demonstrations asked for.
    pub n: usize,
    /// Demonstrations the design belief was built from.
    pub based_on: usize,
    pub design_seconds: f64,
}

/// One finished round: where the expert demonstrated, what it showed and the belief afterwards.
/// The field names are the files' (`rounds.jsonl` of `edirl run`, `summary.json` of `edirl maze`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Round<E, D, S> {
    /// 1-based.
    pub round: usize,
    pub env: E,
    /// The chosen environment's maximin Bayesian regret under the belief it was chosen with, if computed.
    #[serde(default)]
    pub chosen_regret: Option<f64>,
    pub demonstrations: Vec<D>,
    /// The belief's summary after this round's demonstrations.
    pub posterior: S,
    pub design_seconds: f64,
    pub inference_seconds: f64,
}

/// What went wrong, by what failed, so a caller can blame the right thing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// Recorded rounds passed to [`Engine::resume`] do not fit this run.
    #[error("{0}")]
    Resume(String),
    #[error("{0}")]
    Design(String),
    #[error("{0}")]
    Expert(String),
    #[error("{0}")]
    Inference(String),
    /// An observer (typically writing results; its message names the file) failed.
    #[error("{0}")]
    Output(String),
    /// A call out of order (observe with nothing proposed, propose after the last round).
    #[error("{0}")]
    State(String),
    /// A stop was requested ([`crate::interrupt`]) between rounds.
    #[error("interrupted")]
    Interrupted,
}

/// A finished round of learner `L`.
pub type RoundOf<L> = Round<<L as Learner>::Env, <L as Learner>::Demo, <L as Learner>::Summary>;

/// An open round of learner `L`: its proposal and what was observed for it so far.
pub type OpenRound<L> = (Proposal<<L as Learner>::Env>, Vec<<L as Learner>::Demo>);

/// What [`Engine::run`] calls after each round: the record and the belief after it.
pub type OnRound<'a, L> = dyn FnMut(&RoundOf<L>, &<L as Learner>::Belief) -> Result<(), String> + 'a;

/// The step-able loop (see the module docs).
pub struct Engine<L: Learner, D> {
    pub learner: L,
    pub designer: D,
    schedule: Schedule,
    seed: u64,
    rounds: Vec<RoundOf<L>>,
    /// Demonstrations given before the first proposal (a person may start on their own).
    prelude: Vec<L::Demo>,
    pending: Option<OpenRound<L>>,
    /// The belief for the next design and how many demonstrations it was built from (`None`: not computed).
    belief: Option<(L::Belief, usize)>,
    last_summary: Option<L::Summary>,
}

impl<L: Learner, D: Designer<L>> Engine<L, D> {
    pub fn new(learner: L, designer: D, schedule: Schedule, seed: u64) -> Self {
        Engine {
            learner,
            designer,
            schedule,
            seed,
            rounds: Vec::new(),
            prelude: Vec::new(),
            pending: None,
            belief: None,
            last_summary: None,
        }
    }

    /// Continue after rounds already recorded (read back from disk): their environments, demonstrations and
    /// summaries are taken as they are; the belief for the next round is recomputed only when it is needed,
    /// from the same stream, so the run continues exactly as an uninterrupted one. Call before any other step.
    pub fn resume(&mut self, records: Vec<RoundOf<L>>) -> Result<(), EngineError> {
        self.restore(Vec::new(), records, None)
    }

    /// [`Engine::resume`] for a loop with a person: also the demonstrations given before the first proposal and
    /// the open round (its proposal and what was observed for it so far).
    pub fn restore(
        &mut self,
        prelude: Vec<L::Demo>,
        records: Vec<RoundOf<L>>,
        open: Option<OpenRound<L>>,
    ) -> Result<(), EngineError> {
        if !self.rounds.is_empty() || self.pending.is_some() || !self.prelude.is_empty() {
            return Err(EngineError::State("resume: the engine has already started".into()));
        }
        let n_rounds = records.len() + usize::from(open.is_some());
        if n_rounds > self.schedule.rounds {
            return Err(EngineError::Resume(format!(
                "resume: {n_rounds} rounds recorded but only {} configured",
                self.schedule.rounds
            )));
        }
        let check = |round: usize, demos: &[L::Demo]| -> Result<(), EngineError> {
            for (j, d) in demos.iter().enumerate() {
                self.learner
                    .check(d)
                    .map_err(|e| EngineError::Resume(format!("round {round}: demonstration {j}: {e}")))?;
            }
            Ok(())
        };
        check(0, &prelude)?;
        for (i, rec) in records.iter().enumerate() {
            if rec.round != i + 1 {
                return Err(EngineError::Resume(format!("record {i} is for round {}", rec.round)));
            }
            check(rec.round, &rec.demonstrations)?;
        }
        if let Some((p, demos)) = &open {
            if p.round != records.len() + 1 {
                return Err(EngineError::Resume(format!(
                    "the open round is round {} but {} rounds are recorded",
                    p.round,
                    records.len()
                )));
            }
            check(p.round, demos)?;
        }
        self.last_summary = records.last().map(|r| r.posterior.clone());
        self.prelude = prelude;
        self.rounds = records;
        self.pending = open;
        Ok(())
    }

    /// Rounds finished so far.
    pub fn rounds(&self) -> &[RoundOf<L>] {
        &self.rounds
    }

    /// Whether every scheduled round is finished.
    pub fn is_done(&self) -> bool {
        self.rounds.len() >= self.schedule.rounds
    }

    /// The round now asked for, if any.
    pub fn pending(&self) -> Option<&Proposal<L::Env>> {
        self.pending.as_ref().map(|(p, _)| p)
    }

    /// Every demonstration observed, in order.
    pub fn data(&self) -> Vec<L::Demo> {
        let mut all = self.prelude.clone();
        for r in &self.rounds {
            all.extend(r.demonstrations.iter().cloned());
        }
        if let Some((_, d)) = &self.pending {
            all.extend(d.iter().cloned());
        }
        all
    }

    /// The summary of the newest update (`None` before any demonstration).
    pub fn summary(&self) -> Option<&L::Summary> {
        self.last_summary.as_ref()
    }

    /// How many demonstrations were observed (without copying them).
    fn n_observed(&self) -> usize {
        self.prelude.len()
            + self.rounds.iter().map(|r| r.demonstrations.len()).sum::<usize>()
            + self.pending.as_ref().map_or(0, |(_, d)| d.len())
    }

    /// The belief given every demonstration observed (the prior before any), computed if it is out of date.
    pub fn belief(&mut self) -> Result<&L::Belief, EngineError> {
        let n = self.n_observed();
        if !matches!(&self.belief, Some((_, m)) if *m == n) {
            let b = if n == 0 {
                self.learner.prior(&mut Stream::Prior.rng(self.seed)).map_err(EngineError::Inference)?
            } else {
                let (b, s) = self.update(&self.data(), self.rounds.len())?;
                self.last_summary = Some(s);
                b
            };
            self.belief = Some((b, n));
        }
        Ok(&self.belief.as_ref().expect("just computed").0)
    }

    fn update(&mut self, data: &[L::Demo], round: usize) -> Result<(L::Belief, L::Summary), EngineError> {
        // Warm starts use the summary after the round before (as recorded), never one of the data being updated
        // on, so a resumed run warm-starts exactly as an uninterrupted one.
        let previous = self.rounds.iter().find(|r| r.round + 1 == round).map(|r| r.posterior.clone());
        self.learner
            .update(data, previous.as_ref(), Stream::Inference(round).seed(self.seed))
            .map_err(|e| EngineError::Inference(format!("round {round}: {e}")))
    }

    /// The next round's environment (Algorithm 1, line 5). Idempotent while that round is open; demonstrations
    /// observed for an open round are first folded in ([`Engine::close_round`]) if there are any.
    pub fn propose(&mut self) -> Result<&Proposal<L::Env>, EngineError> {
        if matches!(&self.pending, Some((_, d)) if !d.is_empty()) {
            self.close_round()?;
        }
        if self.pending.is_none() {
            let round = self.rounds.len() + 1;
            if round > self.schedule.rounds {
                return Err(EngineError::State(format!("all {} rounds are done", self.schedule.rounds)));
            }
            let t0 = Instant::now();
            let based_on = self.n_observed();
            self.belief()?;
            let belief = &self.belief.as_ref().expect("computed above").0;
            let choice = self
                .designer
                .choose(round, belief, &mut Stream::Design(round).rng(self.seed))
                .map_err(|e| EngineError::Design(format!("round {round}: design: {e}")))?;
            let p = Proposal {
                round,
                env: choice.env,
                regret: choice.regret,
                n: self.schedule.demos_in(round),
                based_on,
                design_seconds: t0.elapsed().as_secs_f64(),
            };
            self.pending = Some((p, Vec::new()));
        }
        Ok(&self.pending.as_ref().expect("set above").0)
    }

    /// Take demonstrations from the expert: for the open round, or (before the first proposal) as a prelude.
    /// Each is checked; nothing is taken if one fails.
    pub fn observe(&mut self, demos: Vec<L::Demo>) -> Result<(), EngineError> {
        for (i, d) in demos.iter().enumerate() {
            self.learner.check(d).map_err(|e| EngineError::Expert(format!("demonstration {i}: {e}")))?;
        }
        match &mut self.pending {
            Some((_, open)) => open.extend(demos),
            None if self.rounds.is_empty() => self.prelude.extend(demos),
            None => {
                return Err(EngineError::State(format!(
                    "round {} is finished and the next one is not proposed yet",
                    self.rounds.len()
                )))
            }
        }
        Ok(())
    }

    /// Finish the open round: update the belief on everything observed and record the round.
    pub fn close_round(&mut self) -> Result<&RoundOf<L>, EngineError> {
        let Some((p, demos)) = self.pending.take() else {
            return Err(EngineError::State("no round is open".into()));
        };
        let t1 = Instant::now();
        let mut data = self.data();
        data.extend(demos.iter().cloned());
        let (belief, summary) = match self.update(&data, p.round) {
            Ok(x) => x,
            Err(e) => {
                self.pending = Some((p, demos));
                return Err(e);
            }
        };
        let inference_seconds = t1.elapsed().as_secs_f64();
        self.belief = Some((belief, data.len()));
        self.last_summary = Some(summary.clone());
        self.rounds.push(Round {
            round: p.round,
            env: p.env,
            chosen_regret: p.regret,
            demonstrations: demos,
            posterior: summary,
            design_seconds: p.design_seconds,
            inference_seconds,
        });
        Ok(self.rounds.last().expect("just pushed"))
    }

    /// The loop with an expert that answers at once: propose, demonstrate, observe, update, until every round
    /// is done. `on_round` sees each new record and the belief after it (to write results as they come).
    pub fn run(
        &mut self,
        expert: &mut dyn Expert<L::Env, L::Demo>,
        on_round: &mut OnRound<'_, L>,
    ) -> Result<(), EngineError> {
        while !self.is_done() {
            crate::interrupt::check().map_err(|_| EngineError::Interrupted)?;
            let p = self.propose()?.clone();
            let demos = expert.demonstrate(p.round, &p.env, p.n).map_err(EngineError::Expert)?;
            for (i, d) in demos.iter().enumerate() {
                let env = self.learner.env_of(d);
                if *env != p.env {
                    return Err(EngineError::Expert(format!(
                        "round {}: demonstration {i} is tagged `{env}` but was requested in `{}`",
                        p.round, p.env
                    )));
                }
            }
            self.observe(demos).map_err(|e| match e {
                EngineError::Expert(m) => EngineError::Expert(format!("round {}: {m}", p.round)),
                e => e,
            })?;
            self.close_round()?;
            let rec = self.rounds.last().expect("closed above");
            let belief = &self.belief.as_ref().expect("updated by close_round").0;
            on_round(rec, belief).map_err(EngineError::Output)?;
        }
        Ok(())
    }

    /// The loop's seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// Environments 0..4; a demonstration is (env, value); the "belief" is the sum of values plus a draw from
    /// the update's stream, so any change of stream or data shows.
    struct Toy {
        updates: usize,
    }
    impl Learner for Toy {
        type Env = u32;
        type Demo = (u32, i64);
        type Belief = (i64, u64);
        type Summary = (i64, u64);
        fn prior(&mut self, rng: &mut ChaCha8Rng) -> Result<(i64, u64), String> {
            Ok((0, rng.random()))
        }
        fn env_of<'a>(&self, d: &'a (u32, i64)) -> &'a u32 {
            &d.0
        }
        fn check(&self, d: &(u32, i64)) -> Result<(), String> {
            if d.0 < 4 {
                Ok(())
            } else {
                Err(format!("environment {} is out of range", d.0))
            }
        }
        fn update(
            &mut self,
            data: &[(u32, i64)],
            previous: Option<&(i64, u64)>,
            seed: u64,
        ) -> Result<((i64, u64), (i64, u64)), String> {
            self.updates += 1;
            let s = data.iter().map(|d| d.1).sum::<i64>() + previous.map_or(0, |p| p.0 % 7);
            Ok(((s, seed), (s, seed)))
        }
    }
    /// Picks environment (belief sum + a draw) mod 4.
    struct Pick;
    impl Designer<Toy> for Pick {
        fn choose(&mut self, _round: usize, b: &(i64, u64), rng: &mut ChaCha8Rng) -> Result<Design<u32>, String> {
            let r: u32 = rng.random_range(0..4);
            Ok(Design { env: ((b.0.unsigned_abs() as u32) + r) % 4, regret: Some(b.0 as f64) })
        }
    }
    /// Demonstrates `round * 10 + i` in the asked environment.
    struct Echo;
    impl Expert<u32, (u32, i64)> for Echo {
        fn demonstrate(&mut self, round: usize, env: &u32, n: usize) -> Result<Vec<(u32, i64)>, String> {
            Ok((0..n).map(|i| (*env, (round * 10 + i) as i64)).collect())
        }
    }
    type Rec = Round<u32, (u32, i64), (i64, u64)>;
    /// A record without its timings.
    type Content = (usize, u32, Option<f64>, Vec<(u32, i64)>, (i64, u64));
    fn content(r: &[Rec]) -> Vec<Content> {
        r.iter().map(|r| (r.round, r.env, r.chosen_regret, r.demonstrations.clone(), r.posterior)).collect()
    }
    fn schedule() -> Schedule {
        Schedule { rounds: 4, per_round: 2, first_round: Some(3) }
    }
    fn engine() -> Engine<Toy, Pick> {
        Engine::new(Toy { updates: 0 }, Pick, schedule(), 42)
    }

    #[test]
    fn run_follows_the_schedule_and_streams() {
        let mut e = engine();
        let mut seen = Vec::new();
        e.run(&mut Echo, &mut |r, b| {
            seen.push((r.round, *b));
            Ok(())
        })
        .unwrap();
        let r = e.rounds();
        assert_eq!(r.len(), 4);
        assert_eq!(r[0].demonstrations.len(), 3, "first_round");
        assert_eq!(r[1].demonstrations.len(), 2);
        // Round k's update uses Stream::Inference(k); one update per round, none for the prior.
        for (k, rec) in r.iter().enumerate() {
            assert_eq!(rec.posterior.1, Stream::Inference(k + 1).seed(42));
            assert_eq!(seen[k].0, k + 1);
        }
        assert_eq!(e.learner.updates, 4);
        // Round 1 was designed with the prior: its regret is the prior belief's sum, 0.
        assert_eq!(r[0].chosen_regret, Some(0.0));
        assert!(e.is_done());
        assert!(matches!(e.propose(), Err(EngineError::State(_))));
    }

    #[test]
    fn resume_continues_exactly() {
        let mut full = engine();
        full.run(&mut Echo, &mut |_, _| Ok(())).unwrap();
        for k in 0..=4 {
            let mut e = engine();
            e.resume(full.rounds()[..k].to_vec()).unwrap();
            e.run(&mut Echo, &mut |_, _| Ok(())).unwrap();
            assert_eq!(content(e.rounds()), content(full.rounds()), "resumed after {k} rounds");
            // Resuming recomputes at most the one belief the next design needs.
            assert_eq!(e.learner.updates, (4 - k) + usize::from(k > 0 && k < 4));
        }
        let mut bad = full.rounds().to_vec();
        bad[1].round = 7;
        assert!(matches!(engine().resume(bad), Err(EngineError::Resume(m)) if m.contains("record 1")));
        let mut bad = full.rounds().to_vec();
        bad[0].demonstrations[0].0 = 9;
        assert!(matches!(engine().resume(bad), Err(EngineError::Resume(m)) if m.contains("round 1: demonstration 0")));
    }

    #[test]
    fn stepping_by_hand_equals_run() {
        let mut full = engine();
        full.run(&mut Echo, &mut |_, _| Ok(())).unwrap();
        let mut e = engine();
        for k in 1..=4 {
            let p = e.propose().unwrap().clone();
            assert_eq!(e.propose().unwrap(), &p, "idempotent while open");
            let demos = Echo.demonstrate(k, &p.env, p.n).unwrap();
            // Several deliveries for one round (a person submitting one at a time) are one round.
            for d in demos {
                e.observe(vec![d]).unwrap();
            }
        }
        // Round 4 is still open (propose closes the open round of the round before); close it by hand.
        assert_eq!(e.rounds().len(), 3);
        e.close_round().unwrap();
        assert_eq!(content(e.rounds()), content(full.rounds()));
        assert!(matches!(e.propose(), Err(EngineError::State(_))));
    }

    #[test]
    fn bad_demonstrations_and_calls_out_of_order() {
        let mut e = engine();
        assert!(matches!(e.close_round(), Err(EngineError::State(_))));
        // Before the first proposal: a prelude the first design already uses.
        e.observe(vec![(1, 5)]).unwrap();
        let p = e.propose().unwrap().clone();
        assert_eq!(p.based_on, 1);
        assert_eq!(p.regret, Some(5.0));
        // One bad demonstration: nothing is taken.
        let err = e.observe(vec![(0, 1), (8, 1)]).unwrap_err();
        assert!(matches!(&err, EngineError::Expert(m) if m.starts_with("demonstration 1:")), "{err:?}");
        assert_eq!(e.data().len(), 1);
        // An expert that answers in the wrong environment.
        struct Wrong;
        impl Expert<u32, (u32, i64)> for Wrong {
            fn demonstrate(&mut self, _: usize, env: &u32, _: usize) -> Result<Vec<(u32, i64)>, String> {
                Ok(vec![((env + 1) % 4, 0)])
            }
        }
        let err = engine().run(&mut Wrong, &mut |_, _| Ok(())).unwrap_err();
        assert!(matches!(&err, EngineError::Expert(m) if m.contains("round 1: demonstration 0 is tagged")), "{err:?}");
        let err = engine().run(&mut Echo, &mut |_, _| Err("out.json: disk full".into())).unwrap_err();
        assert_eq!(err, EngineError::Output("out.json: disk full".into()));
    }

    #[test]
    fn stream_tags_are_distinct() {
        let mut tags: Vec<u64> = vec![Stream::Prior.tag()];
        for k in 0..=999 {
            tags.extend([Stream::Design(k).tag(), Stream::Inference(k).tag(), Stream::Expert(k).tag()]);
        }
        let n = tags.len();
        tags.sort();
        tags.dedup();
        // Design(0) is never used (rounds are 1-based), so its tag may equal Prior's neighbour without harm; the
        // rest must be distinct.
        assert_eq!(tags.len(), n);
    }
}
