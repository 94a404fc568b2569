//! `host-trainer bench`: gradient updates per second of each learner.
//!
//! Each learner is built with the default config (batch 96, 512x2 networks, `threads` from the
//! default config) for two robots (`--robots` for others), its memory filled with random finite
//! transitions, warmed up, then timed over whole updates (sampling, target, critic and actor
//! steps) for about two seconds. `rss_growth_bytes`: how much the process's resident memory grew
//! while the learner was built, filled and trained (Linux `/proc/self/status`; 0 elsewhere) — a
//! proxy for the learner's memory, which the allocator may serve partly from freed pages.

use crate::learner::{make_learner, Algorithm, LearnerConfig};
use crate::rng::Rng;
use shared::{Pose2, Transition, N_ACTIONS, N_BEAMS, OBS_DIM};
use std::time::{Duration, Instant};

/// Robots in the benchmark by default (the paper's two).
pub const BENCH_ROBOTS: usize = 2;

/// The process's resident memory in bytes (0 where `/proc/self/status` cannot be read).
fn rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        })
        .map_or(0, |kb| kb * 1024)
}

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

/// Measures each learner with `robots` robots for about `per_learner`; returns
/// `{learner: {updates_per_s, ...}}`.
pub fn measure(
    cfg: &LearnerConfig,
    per_learner: Duration,
    robots: usize,
) -> anyhow::Result<serde_json::Value> {
    let mut out = serde_json::Map::new();
    for info in crate::learners::LEARNERS {
        let cfg = LearnerConfig {
            algorithm: Algorithm::named(info.name)?,
            ..cfg.clone()
        };
        let rss0 = rss_bytes();
        let mut learner = make_learner(&cfg, robots, 1)?;
        let mut rng = Rng::new(2);
        for step in 0..(cfg.batch * 4) as u32 {
            let joint: Vec<_> = (0..robots as u16)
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
            serde_json::json!({
                "updates_per_s": n as f64 / secs,
                "updates": n,
                "seconds": secs,
                "rss_growth_bytes": rss_bytes().saturating_sub(rss0),
            }),
        );
    }
    Ok(serde_json::json!({
        "batch": cfg.batch,
        "hidden": cfg.hidden,
        "threads": cfg.threads,
        "device": cfg.device,
        "robots": robots,
        "learners": out,
    }))
}

/// The `bench` subcommand: measures every learner at the default config for each robot count
/// and prints the result (JSON when `json`: one object for one count, else an array; otherwise one
/// line per learner and count).
pub fn run_bench(json: bool, robots: &[usize]) -> anyhow::Result<serde_json::Value> {
    let counts = if robots.is_empty() {
        &[BENCH_ROBOTS][..]
    } else {
        robots
    };
    let mut all = Vec::new();
    for &n in counts {
        if n == 0 || n > u16::MAX as usize {
            anyhow::bail!("--robots: {n} robots; accepted 1 to {}", u16::MAX);
        }
        let v = measure(&LearnerConfig::default(), Duration::from_secs(2), n)?;
        if !json {
            for (name, r) in v["learners"].as_object().into_iter().flatten() {
                println!(
                    "{n} robots, {name}: {:.1} updates/s, resident memory +{:.1} MB",
                    r["updates_per_s"].as_f64().unwrap_or(0.0),
                    r["rss_growth_bytes"].as_f64().unwrap_or(0.0) / 1e6
                );
            }
        }
        all.push(v);
    }
    let v = if all.len() == 1 {
        all.remove(0)
    } else {
        serde_json::Value::Array(all)
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(v)
}
