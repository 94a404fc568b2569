//! `host-trainer bench`: gradient updates per second of each learner.
//!
//! Each learner is built with the default config (batch 96, 512x2 networks, `threads` from the
//! default config) for two robots, its memory filled with random finite transitions, warmed up,
//! then timed over whole updates (sampling, target, critic and actor steps) for about a second.

use crate::learner::{make_learner, Algorithm, LearnerConfig};
use crate::learners::rng::Rng;
use shared::{Pose2, Transition, N_ACTIONS, N_BEAMS, OBS_DIM};
use std::time::{Duration, Instant};

/// Robots in the benchmark (the paper's two).
pub const BENCH_ROBOTS: usize = 2;

/// A random finite transition of robot `robot` at `step`.
pub fn random_transition(rng: &mut Rng, robot: u16, step: u32) -> Transition {
    let mut obs = [0.0f32; OBS_DIM];
    let mut next_obs = [0.0f32; OBS_DIM];
    for v in obs.iter_mut().chain(next_obs.iter_mut()) {
        *v = rng.open01();
    }
    Transition {
        robot,
        step,
        episode: 0,
        obs,
        next_obs,
        action: rng.below(N_ACTIONS) as u8,
        policy_action: rng.below(N_ACTIONS) as u8,
        advised_action: rng.below(N_ACTIONS) as u8,
        reward: rng.uniform_sym(10.0),
        flags: 0,
        pose: Pose2::default(),
        ranges_mm: [3500; N_BEAMS],
        policy_version: 0,
    }
}

/// Measures each learner for about `per_learner`; returns `{learner: {updates_per_s, ...}}`.
pub fn measure(cfg: &LearnerConfig, per_learner: Duration) -> anyhow::Result<serde_json::Value> {
    let mut out = serde_json::Map::new();
    for alg in [Algorithm::CmaSaCc, Algorithm::MadpgTdec, Algorithm::Stapp] {
        let cfg = LearnerConfig {
            algorithm: alg,
            ..cfg.clone()
        };
        let mut learner = make_learner(&cfg, BENCH_ROBOTS, 1)?;
        let mut rng = Rng::new(2);
        for step in 0..(cfg.batch * 4) as u32 {
            let joint: Vec<_> = (0..BENCH_ROBOTS as u16)
                .map(|r| random_transition(&mut rng, r, step))
                .collect();
            learner.observe(&joint);
        }
        for _ in 0..5 {
            learner.train_step()?;
        }
        let start = Instant::now();
        let mut n = 0u64;
        while start.elapsed() < per_learner || n < 3 {
            learner.train_step()?;
            n += 1;
        }
        let secs = start.elapsed().as_secs_f64();
        out.insert(
            learner.name().into(),
            serde_json::json!({ "updates_per_s": n as f64 / secs, "updates": n, "seconds": secs }),
        );
    }
    Ok(serde_json::json!({
        "batch": cfg.batch,
        "hidden": cfg.hidden,
        "threads": cfg.threads,
        "device": cfg.device,
        "robots": BENCH_ROBOTS,
        "learners": out,
    }))
}

/// The `bench` subcommand: measures every learner at the default config and prints the result
/// (JSON when `json`, else one line per learner).
pub fn run_bench(json: bool) -> anyhow::Result<serde_json::Value> {
    let v = measure(&LearnerConfig::default(), Duration::from_secs(2))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else if let Some(ls) = v["learners"].as_object() {
        for (name, r) in ls {
            println!(
                "{name}: {:.1} updates/s",
                r["updates_per_s"].as_f64().unwrap_or(0.0)
            );
        }
    }
    Ok(v)
}
