//! Every learner must learn the corridor (tests/common): from uniformly random behaviour, its
//! greedy policy must become "forward" in every cell, which needs the TD target to carry the goal's
//! value back along the corridor. Untrained, the greedy policy is forward in few cells.

mod common;
use common::*;
use host_trainer::learner::{
    make_learner, ActorRelaxation, Algorithm, Learner, LearnerConfig, NextAdvice,
};

fn train(cfg: &LearnerConfig, n: usize, updates: usize) -> (Box<dyn Learner>, usize) {
    let mut l = make_learner(cfg, n, 5).unwrap();
    let before: usize = (0..n).map(|r| forward_cells(l.as_ref(), r)).sum();
    let mut walk = Walk::new(n, 9);
    for _ in 0..600 {
        l.observe(&walk.step());
    }
    for _ in 0..updates {
        l.observe(&walk.step());
        l.train_step().unwrap();
    }
    (l, before)
}

fn check(alg: Algorithm, n: usize) {
    check_cfg(&small(alg), n)
}

fn check_cfg(cfg: &LearnerConfig, n: usize) {
    let alg = cfg.algorithm;
    let (l, before) = train(cfg, n, 1500);
    let after: Vec<usize> = (0..n).map(|r| forward_cells(l.as_ref(), r)).collect();
    assert!(
        after.iter().all(|&c| c == LEN),
        "{alg:?}: greedy forward in {after:?} of {LEN} cells per robot (before: {before} total)"
    );
    assert!(
        before < n * LEN,
        "{alg:?}: untrained policy already optimal, test proves nothing"
    );
    let s = l.stats();
    assert!(s.updates >= 1400 && s.target_updates == s.updates, "{s:?}");
}

#[test]
fn cma_sa_cc_learns_the_corridor() {
    check(Algorithm::CmaSaCc, 2);
}

#[test]
fn madpg_tdec_learns_the_corridor() {
    check(Algorithm::MadpgTdec, 2);
}

#[test]
fn stapp_learns_the_corridor() {
    check(Algorithm::Stapp, 2);
}

#[test]
fn cma_sa_cc_learns_the_corridor_with_gumbel_softmax_and_max_advice() {
    let cfg = LearnerConfig {
        actor_relaxation: ActorRelaxation::GumbelSoftmax,
        next_advice: NextAdvice::Max,
        ..small(Algorithm::CmaSaCc)
    };
    check_cfg(&cfg, 2);
}

#[test]
fn the_joint_baselines_work_with_a_single_robot() {
    for alg in [Algorithm::MadpgTdec, Algorithm::Stapp] {
        check(alg, 1);
    }
}
