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

/// The default config (512x2, batch 96, gamma 0.99, kappa 250, reward_scale 0.01) on the corridor
/// with the code's reward magnitudes (step -100, goal +1000): every learner stays finite and
/// learns. Slow in debug; run with
/// `cargo test --release -p host-trainer --test learners_learn -- --ignored --nocapture`.
#[test]
#[ignore = "seconds per learner with 512x2 networks; run in release"]
fn default_config_learns_the_corridor_at_code_reward_scale() {
    for alg in [Algorithm::CmaSaCc, Algorithm::MadpgTdec, Algorithm::Stapp] {
        let cfg = LearnerConfig {
            algorithm: alg,
            ..Default::default()
        };
        let mut l = make_learner(&cfg, 2, 5).unwrap();
        let mut walk = Walk::new(2, 9);
        let t0 = std::time::Instant::now();
        let mut last = None;
        for i in 0..3000 {
            let mut step = walk.step();
            for t in step.iter_mut() {
                t.reward *= 1000.0;
            }
            l.observe(&step);
            if i >= 100 {
                last = l.train_step().unwrap().or(last);
            }
        }
        let cells: Vec<usize> = (0..2).map(|r| forward_cells(l.as_ref(), r)).collect();
        println!(
            "{alg:?}: forward cells {cells:?}, last losses {last:?}, stats {:?}, {:.1}s",
            l.stats(),
            t0.elapsed().as_secs_f64()
        );
        assert!(cells.iter().all(|&c| c == LEN), "{alg:?}: {cells:?}");
        assert_eq!(l.stats().skipped_nonfinite_loss, 0);
    }
}
