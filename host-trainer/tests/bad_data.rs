//! NaN/Inf never reaches training; non-finite updates are skipped and counted;
//! a learner whose updates stay non-finite reports divergence.

mod common;
use common::*;
use host_trainer::learner::{make_learner, Algorithm, LearnerConfig};

fn all() -> [Algorithm; 3] {
    ["cma-sa-cc", "madpg-tdec", "stapp"].map(named)
}

#[test]
fn nonfinite_samples_are_counted_and_not_stored() {
    for alg in all() {
        let cfg = LearnerConfig {
            next_advice: host_trainer::learner::NextAdvice::Max,
            ..small(alg)
        };
        let mut l = make_learner(&cfg, 2, 1).unwrap();
        let mut walk = Walk::new(2, 3);
        for i in 0..30 {
            let mut step = walk.step();
            match i % 3 {
                0 => step[0].obs[3] = f32::NAN,
                1 => step[1].next_obs[0] = f32::INFINITY,
                _ => step[0].reward = f32::NEG_INFINITY,
            }
            l.observe(&step);
        }
        let s = l.stats();
        assert_eq!(s.skipped_nonfinite, 30, "{alg:?} {s:?}");
        // Joint learners drop the whole step; CMA-SA&CC keeps the good robot's sample.
        let expect = if alg == named("cma-sa-cc") { 30 } else { 0 };
        assert_eq!(s.replay_len, expect, "{alg:?} {s:?}");
        // A reward finite in f32 but not after scaling is refused too.
        let cfg = LearnerConfig {
            reward_scale: 1e30,
            ..cfg
        };
        let mut l = make_learner(&cfg, 2, 1).unwrap();
        let mut step = walk.step();
        step[0].reward = 1e20;
        l.observe(&step);
        assert_eq!(l.stats().skipped_nonfinite, 1, "{alg:?}");
    }
}

#[test]
fn nonfinite_losses_are_skipped_then_divergence_is_reported() {
    for alg in all() {
        // A learning rate of 1e30 blows the weights up after the first step.
        let cfg = LearnerConfig {
            lr: 1e30,
            divergence_limit: 7,
            hidden: vec![16, 16],
            ..small(alg)
        };
        let mut l = make_learner(&cfg, 2, 1).unwrap();
        let mut walk = Walk::new(2, 3);
        for _ in 0..100 {
            l.observe(&walk.step());
        }
        let mut err = None;
        for _ in 0..50 {
            match l.train_step() {
                Ok(_) => {}
                Err(e) => {
                    err = Some(e);
                    break;
                }
            }
        }
        let e = err.unwrap_or_else(|| panic!("{alg:?}: no divergence reported: {:?}", l.stats()));
        let s = l.stats();
        assert_eq!(e.consecutive, 7);
        assert_eq!(s.skipped_nonfinite_loss, 7, "{alg:?} {s:?}");
        assert!(s.updates <= 3, "{alg:?} {s:?}");
        let msg = e.to_string();
        assert!(
            msg.contains("diverged") && msg.contains("divergence_limit"),
            "{msg}"
        );
    }
}

#[test]
fn incomplete_joint_steps_are_counted() {
    for alg in [named("madpg-tdec"), named("stapp")] {
        let mut l = make_learner(&small(alg), 2, 1).unwrap();
        let mut walk = Walk::new(2, 3);
        let step = walk.step();
        l.observe(&step[..1]);
        let mut dup = step.clone();
        dup[1].robot = 0;
        l.observe(&dup);
        // The lone robot 0 of the first call, then the first robot 0 of `dup`.
        assert_eq!(l.stats().skipped_incomplete, 2, "{alg:?}");
        assert_eq!(l.stats().replay_len, 0);
        // Robot 1 completes the step begun by dup's second robot 0.
        l.observe(&step[1..]);
        assert_eq!(l.stats().replay_len, 1);
        // Transitions passed one at a time as they arrive join into joint steps too.
        let step = walk.step();
        l.observe(&step[1..]);
        l.observe(&step[..1]);
        assert_eq!(l.stats().replay_len, 2);
        l.observe(&[step[0].clone()]);
        let mut far = step[1].clone();
        far.robot = 9;
        l.observe(&[far]);
        assert_eq!(l.stats().skipped_incomplete, 3, "{alg:?}");
    }
}

#[test]
fn bad_configs_are_refused_with_the_field_named() {
    let bad = [
        (
            LearnerConfig {
                lr: f64::NAN,
                ..Default::default()
            },
            "learner.lr",
        ),
        (
            LearnerConfig {
                gamma: 1.0,
                ..Default::default()
            },
            "learner.gamma",
        ),
        (
            LearnerConfig {
                batch: 0,
                ..Default::default()
            },
            "learner.batch",
        ),
        (
            LearnerConfig {
                hidden: vec![],
                ..Default::default()
            },
            "learner.hidden",
        ),
        (
            LearnerConfig {
                device: "tpu".into(),
                ..Default::default()
            },
            "learner.device",
        ),
        (
            LearnerConfig {
                kappa: 0,
                ..Default::default()
            },
            "learner.kappa",
        ),
    ];
    for (cfg, field) in bad {
        let e = make_learner(&cfg, 2, 1)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains(field), "{field}: {e:?}");
    }
    assert!(make_learner(&LearnerConfig::default(), 0, 1).is_err());
}

#[test]
fn training_refuses_the_one_attempt_test_mode() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("once.toml");
    std::fs::write(&file, "[sim]\nattempts = \"once\"\n").unwrap();
    let runs = format!(
        "run.runs_dir={:?}",
        dir.path().join("runs").display().to_string()
    );
    let e = host_trainer::launch::resolve_config(&file, std::slice::from_ref(&runs), false)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("sim.attempts") && e.contains("repeat"), "{e:?}");
    assert!(e.contains("once.toml"), "{e:?}");
    // The same file with the default trains.
    std::fs::write(&file, "[sim]\nattempts = \"repeat\"\n").unwrap();
    assert!(host_trainer::launch::resolve_config(&file, &[runs], false).is_ok());
}

/// Whatever arrives (robot ids out of range, duplicated or missing robots, step gaps, any flags,
/// NaN anywhere), `observe` and `train_step` neither panic nor store a non-finite sample.
#[test]
fn arbitrary_traffic_never_panics_or_poisons_training() {
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = move |n: u64| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x % n
    };
    for alg in all() {
        let cfg = LearnerConfig {
            batch: 8,
            ..small(alg)
        };
        let mut l = make_learner(&cfg, 3, 1).unwrap();
        let mut walk = Walk::new(3, 5);
        for _ in 0..400 {
            let mut step = walk.step();
            for t in step.iter_mut() {
                match rnd(12) {
                    0 => t.robot = rnd(70) as u16,
                    1 => {
                        t.obs[rnd(29) as usize] =
                            [f32::NAN, f32::INFINITY, -f32::INFINITY][rnd(3) as usize]
                    }
                    2 => t.step = rnd(1000) as u32,
                    3 => t.flags = rnd(64) as u8,
                    4 => t.episode = rnd(3) as u32,
                    5 => t.reward = f32::MAX,
                    _ => {}
                }
            }
            let keep = 1 + rnd(3) as usize;
            l.observe(&step[..keep]);
            if let Ok(Some(losses)) = l.train_step() {
                assert!(
                    losses.critic.is_finite() && losses.actor.is_finite(),
                    "{alg:?} {losses:?}"
                );
            }
        }
        let s = l.stats();
        assert!(s.skipped_nonfinite > 0 && s.updates > 0, "{alg:?} {s:?}");
    }
}
