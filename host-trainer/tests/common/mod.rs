//! A tiny corridor task for the learners' tests: each robot walks a corridor of `LEN` cells;
//! action 2 (forward) moves it one cell toward the goal at the end, action 0 and 4 move it back,
//! 1 and 3 stay. Each step costs -0.1, reaching the goal gives +1 and ends the episode. The optimal
//! greedy policy is "forward" in every cell, which a learner only finds by bootstrapping the
//! value of the goal back along the corridor (off-policy, from uniformly random actions).
#![allow(dead_code)]

use host_trainer::learner::Learner;
use shared::{flags, Pose2, Transition, N_BEAMS, OBS_DIM};

pub const LEN: usize = 5;
pub const FORWARD: u8 = 2;

/// Observation of cell `p`: one-hot in the first `LEN` values (the rest 0.5, like ranges).
pub fn obs(p: usize) -> [f32; OBS_DIM] {
    let mut o = [0.5f32; OBS_DIM];
    for (i, v) in o.iter_mut().take(LEN + 1).enumerate() {
        *v = (i == p) as u8 as f32;
    }
    o
}

/// Deterministic xorshift for the behaviour policy (independent of the learner's RNG).
pub struct Walk {
    pub state: u64,
    pub pos: Vec<usize>,
    pub step: Vec<u32>,
    pub episode: Vec<u32>,
}

impl Walk {
    pub fn new(n: usize, seed: u64) -> Self {
        Self {
            state: seed | 1,
            pos: vec![0; n],
            step: vec![0; n],
            episode: vec![0; n],
        }
    }

    fn rand(&mut self, n: u64) -> u64 {
        self.state ^= self.state << 13;
        self.state ^= self.state >> 7;
        self.state ^= self.state << 17;
        self.state % n
    }

    /// One step of every robot with a uniformly random action; the advisor suggests forward.
    pub fn step(&mut self) -> Vec<Transition> {
        let n = self.pos.len();
        (0..n)
            .map(|r| {
                let a = self.rand(5) as u8;
                let p = self.pos[r];
                let np = match a {
                    2 => p + 1,
                    0 | 4 => p.saturating_sub(1),
                    _ => p,
                };
                let goal = np >= LEN;
                let t = Transition {
                    robot: r as u16,
                    step: self.step[r],
                    episode: self.episode[r],
                    obs: obs(p),
                    next_obs: obs(np.min(LEN)),
                    action: a,
                    policy_action: a,
                    advised_action: FORWARD,
                    reward: if goal { 1.0 } else { -0.1 },
                    flags: if goal { flags::DONE | flags::GOAL } else { 0 },
                    pose: Pose2::default(),
                    ranges_mm: [3500; N_BEAMS],
                    policy_version: 0,
                };
                self.step[r] += 1;
                if goal {
                    self.pos[r] = 0;
                    self.episode[r] += 1;
                } else {
                    self.pos[r] = np;
                }
                t
            })
            .collect()
    }
}

/// Cells (of 0..LEN) where robot `robot`'s greedy action is forward.
pub fn forward_cells(l: &dyn Learner, robot: usize) -> usize {
    let o: Vec<_> = (0..LEN).map(obs).collect();
    l.act(robot, &o).iter().filter(|&&a| a == FORWARD).count()
}

/// A small, fast config for tests.
pub fn small(alg: host_trainer::learner::Algorithm) -> host_trainer::learner::LearnerConfig {
    host_trainer::learner::LearnerConfig {
        algorithm: alg,
        hidden: vec![64, 64],
        batch: 32,
        memory: 5000,
        gamma: 0.9,
        kappa: 1,
        tau: 0.05,
        reward_scale: 1.0,
        ..Default::default()
    }
}

/// The registered learner `name` (tests name the learners they test).
pub fn named(name: &str) -> host_trainer::learner::Algorithm {
    host_trainer::learner::Algorithm::named(name).unwrap()
}
