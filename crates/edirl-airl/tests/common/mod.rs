//! The toy world the experiment tests share: PointReach designs (one disabled) and a tiny profile (seconds, not
//! a result).

// Each test binary uses a different part of this module.
#![allow(dead_code)]
use edirl_airl::experiment::{Method, Plan, Profile, Sets};
use edirl_airl::units::World;
use edirl_airl::{AirlConfig, BcConfig, PolicyMin, RimeConfig, VStar};
use edirl_learn::{PointReach, PointReachDesign, PpoConfig};
use std::collections::BTreeMap;

pub struct Reach {
    designs: BTreeMap<String, PointReachDesign>,
}

impl Reach {
    pub fn new() -> Self {
        let d = |x: f32, y: f32| PointReachDesign { target: [x, y], ..PointReachDesign::default() };
        let mut designs = BTreeMap::new();
        designs.insert("base".to_string(), d(0.5, 0.5));
        designs.insert("d1".to_string(), d(-0.8, 0.5));
        designs.insert("d2".to_string(), d(0.5, -0.8));
        designs.insert("d3".to_string(), d(-0.8, -0.8));
        designs.insert("t1".to_string(), d(0.0, 0.8));
        designs.insert("t2".to_string(), d(0.8, 0.0));
        // Disabled: the force moves nothing (the paper's disabled design has an empty action box).
        designs.insert("off".to_string(), PointReachDesign { mass: 1e12, ..d(0.5, 0.5) });
        Reach { designs }
    }
}

impl Default for Reach {
    fn default() -> Self {
        Self::new()
    }
}

impl World for Reach {
    type E = PointReach;
    fn task(&self) -> &str {
        "point_reach"
    }
    fn make(&self, key: &str, _copy: usize) -> Result<PointReach, String> {
        let mut e = PointReach::new(PointReachDesign::default());
        e.horizon = 30;
        let d = self.designs.get(key).ok_or_else(|| format!("unknown design {key:?}"))?;
        e.set_design_checked(*d)?;
        Ok(e)
    }
    fn disabled(&self, key: &str) -> bool {
        key == "off"
    }
}

trait SetDesign {
    fn set_design_checked(&mut self, d: PointReachDesign) -> Result<(), String>;
}
impl SetDesign for PointReach {
    fn set_design_checked(&mut self, d: PointReachDesign) -> Result<(), String> {
        edirl_learn::Env::set_design(self, d)
    }
}

pub fn ppo(steps: u64) -> PpoConfig {
    PpoConfig { total_timesteps: steps, n_envs: 2, n_steps: 240, anneal_lr: true, ..PpoConfig::default() }
}

pub fn airl(iterations: usize) -> AirlConfig {
    AirlConfig { iterations, ppo: ppo(0), disc_batch: 128, disc_steps: 4, snapshots: 2, ..AirlConfig::default() }
}

pub fn profile() -> Profile {
    Profile {
        name: "tiny".into(),
        rounds: 3,
        per_round: 2,
        subset: 4,
        airl: airl(3),
        airl_me: airl(2),
        airl_baseline: airl(3),
        gail: AirlConfig { kind: edirl_airl::Kind::Gail, ..airl(3) },
        bc: BcConfig { epochs: 2, ..BcConfig::default() },
        inner_ppo: ppo(960),
        rollouts: 3,
        policy_min: PolicyMin::BestGuess,
        v_star: VStar::Own,
        inner_warm_start: None,
        eval_ppo: ppo(960),
        eval_episodes: 2,
        expert_ppo: ppo(4_800),
        demos_per_design: 6,
        rime: RimeConfig {
            iterations: 2,
            ppo: PpoConfig { n_steps: 120, batch_size: 40, n_epochs: 2, ..RimeConfig::default().ppo },
            disc_hidden: vec![16, 16],
            disc_batch: 32,
            warmup_passes: 2,
            ..RimeConfig::default()
        },
    }
}

pub fn plan(methods: Vec<Method>, demo: &[&str]) -> Plan {
    Plan {
        methods,
        seeds: vec![0],
        profile: profile(),
        sets: Sets {
            base: "base".into(),
            demo: demo.iter().map(|s| s.to_string()).collect(),
            test: vec!["t1".into(), "t2".into()],
        },
        budget: false,
    }
}
