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
    check(named("cma-sa-cc"), 2);
}

#[test]
fn madpg_tdec_learns_the_corridor() {
    check(named("madpg-tdec"), 2);
}

#[test]
fn stapp_learns_the_corridor() {
    check(named("stapp"), 2);
}

#[test]
fn ddpg_learns_the_corridor() {
    check(named("ddpg"), 2);
}

#[test]
fn cma_sa_cc_learns_the_corridor_with_gumbel_softmax_and_max_advice() {
    let cfg = LearnerConfig {
        actor_relaxation: ActorRelaxation::GumbelSoftmax,
        next_advice: NextAdvice::Max,
        ..small(named("cma-sa-cc"))
    };
    check_cfg(&cfg, 2);
}

#[test]
fn the_joint_baselines_work_with_a_single_robot() {
    for alg in [named("madpg-tdec"), named("stapp")] {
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
    for alg in [named("cma-sa-cc"), named("madpg-tdec"), named("stapp")] {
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

/// The ablation switch still learns: CMA-SA&CC without a^j in the critic (input 34); and the
/// entropy bonus leaves learning intact (MADPG-TDEC's loss path; all learners share the bonus).
#[test]
fn ablation_and_entropy_switches_still_learn_the_corridor() {
    let cfg = LearnerConfig {
        critic_advice: false,
        ..small(named("cma-sa-cc"))
    };
    check_cfg(&cfg, 2);
    let cfg = LearnerConfig {
        actor_entropy: 0.01,
        ..small(named("madpg-tdec"))
    };
    check_cfg(&cfg, 2);
}

/// Clipped double-Q (`twin_critics`) leaves every learner able to carry the goal's value back.
#[test]
fn twin_critics_still_learn_the_corridor() {
    for alg in [named("cma-sa-cc"), named("madpg-tdec"), named("stapp")] {
        let cfg = LearnerConfig {
            twin_critics: true,
            ..small(alg)
        };
        check_cfg(&cfg, 2);
    }
}

/// Advice imitation alone teaches the advised action: with rewards scaled to nothing the critic
/// carries no signal, so only the imitation term can make the actor "forward" (the corridor's
/// advised action) in every cell; without it the actor stays where it started.
#[test]
fn advice_imitation_teaches_the_advised_action() {
    let base = LearnerConfig {
        reward_scale: 1e-9,
        ..small(named("cma-sa-cc"))
    };
    let with = LearnerConfig {
        advice_imitation: 1.0,
        advice_imitation_halflife: 10_000,
        ..base.clone()
    };
    let (l, before) = train(&with, 2, 300);
    let after: Vec<usize> = (0..2).map(|r| forward_cells(l.as_ref(), r)).collect();
    assert!(
        before < 2 * LEN,
        "untrained actor already forward everywhere"
    );
    assert_eq!(after, vec![LEN, LEN], "with imitation (before: {before})");
    let (l, _) = train(&base, 2, 300);
    let after: usize = (0..2).map(|r| forward_cells(l.as_ref(), r)).sum();
    assert!(
        after < 2 * LEN,
        "without imitation and reward the actor became forward: {after}"
    );
}
