//! The learners, one algorithm per file over the shared DDPG core (`ddpg_core.rs`), and their one
//! registry.
//!
//! Each algorithm file ends in a [`LearnerInfo`]: its name, how to build it, and what the rest of
//! the cloud has to know about it (who its policies are addressed to, what its robots run
//! differently in an experiment, which column of the paper's tables it is compared with).
//! [`LEARNERS`] lists them. The trainer, the evaluation and the experiments read these facts here
//! instead of comparing learner names, so a new learner is one file plus one line below
//! (docs/learners.md, "Adding a learner").

use crate::learner::{Learner, LearnerConfig};

pub mod cma_sa_cc;
pub mod ddpg;
pub mod ddpg_core;
pub mod madpg_tdec;
pub mod stapp;

/// Every learner a config may name (`learner.algorithm`), in display order (the order of the
/// paper comparisons, figure legends and the list an unknown name is answered with).
pub static LEARNERS: &[LearnerInfo] = &[
    // The paper's method, its baselines, then learners the paper did not run; one line each.
    cma_sa_cc::INFO,
    madpg_tdec::INFO,
    stapp::INFO,
    ddpg::INFO,
];

/// The registered learner called `name`.
pub fn find(name: &str) -> Option<&'static LearnerInfo> {
    LEARNERS.iter().find(|l| l.name == name)
}

/// Builds a learner for `n_robots` robots from `cfg`, seeded by `seed`.
pub type Build =
    fn(cfg: &LearnerConfig, n_robots: usize, seed: u64) -> anyhow::Result<Box<dyn Learner>>;

/// What one learner is, for everything outside its own file.
#[derive(Debug, Clone, Copy)]
pub struct LearnerInfo {
    /// `learner.algorithm` in a config, `learner` in an experiment plan, the learner a checkpoint
    /// belongs to.
    pub name: &'static str,
    /// How reports and messages call it ("CMA-SA&CC").
    pub label: &'static str,
    pub build: Build,
    pub policies: Policies,
    /// Applied to every run of this learner in an experiment, before the variant's own overrides.
    pub robots: RobotSetup,
    /// Its column in the paper's tables; `None` for a learner the paper did not run.
    pub paper: Option<PaperColumn>,
}

impl LearnerInfo {
    /// Does every robot get its own policy? Then a run trained with n robots has n policies and
    /// cannot drive more robots than that.
    pub fn per_robot(&self) -> bool {
        self.policies == Policies::PerRobot
    }
}

/// Who the learner's policy frames are addressed to (`PolicyHeader.target`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policies {
    /// One policy for every robot (`shared::ALL_ROBOTS`).
    Shared,
    /// Robot i runs policy i (one network head per robot).
    PerRobot,
}

/// What the robots run differently for a learner in an experiment. The paper's baselines have
/// neither the self-advice module's exploration nor the collision controller (Phases 2 and 3 are
/// CMA-SA&CC's); a plain `train` run keeps its config as it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RobotSetup {
    /// Turn the collision controller off (`agent.collision.on = false`).
    pub no_collision_controller: bool,
    /// Explore with a uniformly random action instead of the advised one
    /// (`agent.explore.with = "Random"`, the same epsilon schedule).
    pub random_exploration: bool,
    /// No self-advice when the policy is stuck (`agent.advice.stuck_steps = 0`): the fallback is
    /// Phase 2's, which the baselines do not have.
    pub no_stuck_advice: bool,
}

impl RobotSetup {
    /// As CMA-SA&CC: the robots run as configured.
    pub const AS_CONFIGURED: Self = Self {
        no_collision_controller: false,
        random_exploration: false,
        no_stuck_advice: false,
    };
    /// As the paper's baselines: no collision controller, random exploration, no advice when
    /// stuck.
    pub const BASELINE: Self = Self {
        no_collision_controller: true,
        random_exploration: true,
        no_stuck_advice: true,
    };

    /// The `--set` overrides (`section.key=value`) that give a run this setup. The only place
    /// that names these agent config keys.
    pub fn sets(&self) -> Vec<String> {
        let mut s = Vec::new();
        if self.no_collision_controller {
            s.push("agent.collision.on=false".to_string());
        }
        if self.random_exploration {
            s.push("agent.explore.with=\"Random\"".to_string());
        }
        if self.no_stuck_advice {
            s.push("agent.advice.stuck_steps=0".to_string());
        }
        s
    }
}

/// A learner's place in the paper's tables (docs/paper-facts.md#results).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PaperColumn {
    /// Column of the paper's tables: 0 is the paper's own method, the others its baselines.
    pub column: usize,
    /// Short name in the report's comparisons ("CMA").
    pub short: &'static str,
}

/// The learners the paper compares, by column (the paper's method first).
pub fn paper_learners() -> Vec<&'static LearnerInfo> {
    let mut v: Vec<&LearnerInfo> = LEARNERS.iter().filter(|l| l.paper.is_some()).collect();
    v.sort_by_key(|l| l.paper.map(|p| p.column));
    v
}

/// Registered names, in display order, for error messages.
pub fn names() -> &'static [&'static str] {
    static NAMES: std::sync::OnceLock<Vec<&'static str>> = std::sync::OnceLock::new();
    NAMES.get_or_init(|| LEARNERS.iter().map(|l| l.name).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_paper_columns_distinct() {
        let mut n: Vec<&str> = names().to_vec();
        n.sort_unstable();
        n.dedup();
        assert_eq!(n.len(), LEARNERS.len());
        let cols: Vec<usize> = paper_learners()
            .iter()
            .filter_map(|l| l.paper.map(|p| p.column))
            .collect();
        assert_eq!(cols, (0..cols.len()).collect::<Vec<_>>());
    }

    #[test]
    fn every_learner_builds_and_reports_its_own_info() {
        let cfg = LearnerConfig {
            hidden: vec![8],
            batch: 4,
            memory: 16,
            ..Default::default()
        };
        for info in LEARNERS {
            let l = (info.build)(&cfg, 2, 1).unwrap();
            assert_eq!((l.name(), l.info().label), (info.name, info.label));
        }
    }
}
