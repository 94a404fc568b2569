//! Evaluation with the paper's test protocol (Sec. V-B): the trained policy, frozen and quantised
//! exactly as the robots run it, no exploration, random goals; `runs` runs of `minutes` minutes of
//! simulated time (5 x 5 min = 5 x 1200 steps of 0.25 s); the median team success rate.
//!
//! The sim runs in-process (sim-host lib); the policy reaches the robots as authenticated policy
//! frames in the first step, like in training. Works on any map the sim loads, including one the
//! policy was not trained on (a bare ROS map_server YAML has no start set: robots start at
//! sampled free poses).
//!
//! Definitions (per run): a goal attempt ends in a goal, a collision or a 500-step timeout;
//! success rate = goals / finished attempts (attempts still open when the run ends are not
//! counted); team success = all robots' goals / all finished attempts; `lazy_index` = goals of the
//! robot with the fewest goals / all goals (0.5 for two equally productive robots, 0 when one
//! robot scores everything: STAPP's "lazy agent"); `mean_path_length` = mean metres driven per
//! successful attempt.

use crate::broadcast::Broadcaster;
use crate::calibration::{self, Calibration};
use crate::config::ExperimentConfig;
use crate::learner::{make_learner, Learner};
use crate::metrics::{Outcome, Tally};
use crate::run_dir::{parse_key, RunDir};
use serde::Serialize;
use shared::{encode, AuthKey, Message, ALL_ROBOTS, MAX_FRAME, OBS_DIM};
use sim_host::world::EventKind;
use std::path::{Path, PathBuf};

/// What to evaluate on.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub map: PathBuf,
    /// Start set name or index; `None`: the run's `sim.start_set`.
    pub start_set: Option<String>,
    pub runs: u32,
    pub minutes: f64,
    /// Goal-draw seed of run 0 (run k uses seed + k); `None`: the run's seed + 1000.
    pub seed: Option<u64>,
}

/// One evaluation run.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub seed: u64,
    pub steps: u32,
    pub per_agent: Vec<Tally>,
    pub team: Tally,
    pub team_success: f64,
    pub per_agent_success: Vec<f64>,
    pub lazy_index: f64,
    pub path_length_sum: f64,
}

/// The result `eval` prints.
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    pub map: String,
    pub start_set: String,
    pub runs: u32,
    pub steps_per_run: u32,
    pub median_team_success: f64,
    pub team_success_per_run: Vec<f64>,
    /// Success rate of each robot, pooled over the runs.
    pub per_agent_success: Vec<f64>,
    pub collisions: u64,
    pub collisions_per_run: Vec<u64>,
    pub goals: u64,
    pub lazy_index: f64,
    pub mean_path_length: f64,
    pub policy_accepted: bool,
    pub per_run: Vec<RunResult>,
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// The policy frames (header + chunks, authenticated) a robot team needs: one shared policy, or
/// one per robot for STAPP.
/// Quantised like the trainer quantises (`Broadcaster::for_run`, calibrated on `calib`).
pub fn policy_frames(
    learner: &dyn Learner,
    cfg: &ExperimentConfig,
    run_id: u64,
    key: AuthKey,
    calib: &[[f32; OBS_DIM]],
) -> anyhow::Result<Vec<Vec<u8>>> {
    let n = cfg.robots.count;
    let mut bc = Broadcaster::for_run(cfg, run_id, key, 0);
    let targets: Vec<(u16, usize)> = if learner.name() == "stapp" {
        (0..n).map(|r| (r as u16, r)).collect()
    } else {
        vec![(ALL_ROBOTS, 0)]
    };
    let mut frames = Vec::new();
    let mut buf = vec![0u8; MAX_FRAME];
    for (target, robot) in targets {
        let layers = learner.actor_layers(robot);
        let (h, chunks) = bc.build_policy(&layers, target, 1, calib)?;
        let mut seq = 0u32;
        let mut push = |m: Message, frames: &mut Vec<Vec<u8>>| -> anyhow::Result<()> {
            let n = encode(&m, run_id, seq, Some(&key), &mut buf)
                .map_err(|e| anyhow::anyhow!("encode: {e:?}"))?;
            seq += 1;
            frames.push(buf[..n].to_vec());
            Ok(())
        };
        push(Message::PolicyHeader(h), &mut frames)?;
        for c in chunks {
            push(Message::PolicyChunk(c), &mut frames)?;
        }
    }
    Ok(frames)
}

/// Runs the protocol with `learner`'s current actor, quantised with the calibration set `calib`
/// (the trainer's; `None`: recorded in the evaluation's world with the advisor driving, see
/// `crate::calibration`).
pub fn evaluate(
    learner: &dyn Learner,
    cfg: &ExperimentConfig,
    opts: &EvalOptions,
    calib: Option<&[[f32; OBS_DIM]]>,
) -> anyhow::Result<EvalResult> {
    let map = sim_host::map::load(&opts.map).map_err(|e| anyhow::anyhow!("{e}"))?;
    let n = cfg.robots.count;
    let mut sim_cfg = cfg.sim.clone();
    if let Some(s) = &opts.start_set {
        anyhow::ensure!(
            map.start_set(s).is_some(),
            "--start-set {s:?}: map {} has start sets {:?} (a name or an index is accepted)",
            opts.map.display(),
            map.start_sets
                .iter()
                .map(|s| s.name.clone())
                .collect::<Vec<_>>()
        );
        sim_cfg.start_set = s.clone();
    } else if !sim_cfg.start_set.is_empty() && map.start_set(&sim_cfg.start_set).is_none() {
        // The run's start set does not exist on this map: use the map's first (or sampled poses).
        sim_cfg.start_set = String::new();
    }
    let steps = (opts.minutes * 60.0 / 0.25).round().max(1.0) as u32;
    let run_id = 0xE7A1;
    let key = AuthKey([0x5A; 32]);
    let mut agent = cfg.agent;
    agent.run_id = run_id;
    agent.auth_key = Some(key);
    agent.eval = true;
    agent.explore = false;
    agent.driver = agent_core::Driver::Policy;
    let base_seed = opts.seed.unwrap_or(cfg.run.seed + 1000);
    let recorded;
    let calib = match calib {
        Some(c) if !c.is_empty() => c,
        _ => {
            let mut advisor = agent;
            advisor.driver = agent_core::Driver::Advice;
            let mut sim = sim_host::sim::Sim::new(&map, &sim_cfg, &advisor, n, base_seed ^ 0xCA11)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let steps = cfg.broadcast.calib_samples.div_ceil(n.max(1)).max(1) as u32;
            recorded =
                calibration::record(&mut sim, steps, cfg.broadcast.calib_samples, run_id, &key);
            recorded.samples()
        }
    };
    let frames = policy_frames(learner, cfg, run_id, key, calib)?;
    let mut per_run = Vec::new();
    let mut accepted = true;
    for k in 0..opts.runs {
        let seed = base_seed + k as u64;
        let mut sim = sim_host::sim::Sim::new(&map, &sim_cfg, &agent, n, seed)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut per_agent = vec![Tally::default(); n];
        let mut team = Tally::default();
        let mut path = vec![0f64; n];
        let mut path_success = 0f64;
        let mut last: Vec<(f32, f32)> = sim
            .world()
            .robots()
            .iter()
            .map(|r| (r.pose.x, r.pose.y))
            .collect();
        let none: [&[u8]; 0] = [];
        for t in 0..steps {
            let out = if t == 0 {
                sim.step(&frames)
            } else {
                sim.step(&none)
            };
            for (i, r) in sim.world().robots().iter().enumerate() {
                let (x, y) = (r.pose.x, r.pose.y);
                let d =
                    (((x - last[i].0) as f64).powi(2) + ((y - last[i].1) as f64).powi(2)).sqrt();
                if d < 0.5 {
                    path[i] += d;
                }
                last[i] = (x, y);
            }
            for e in &out.events {
                let i = e.robot as usize;
                if i >= n {
                    continue;
                }
                let o = match e.kind {
                    EventKind::Goal => Outcome::Success,
                    EventKind::Collision => Outcome::Collision,
                    EventKind::Timeout => Outcome::Timeout,
                };
                per_agent[i].add(o);
                team.add(o);
                if o == Outcome::Success {
                    path_success += path[i];
                }
                path[i] = 0.0;
            }
            if t == 0 {
                accepted &= sim.agents().iter().all(|a| a.policy_version() > 0);
            }
        }
        let goals: Vec<u64> = per_agent.iter().map(|t| t.successes).collect();
        let total: u64 = goals.iter().sum();
        let lazy = if total == 0 {
            0.0
        } else {
            *goals.iter().min().unwrap_or(&0) as f64 / total as f64
        };
        per_run.push(RunResult {
            seed,
            steps,
            team_success: team.success_rate(),
            per_agent_success: per_agent.iter().map(|t| t.success_rate()).collect(),
            per_agent,
            team,
            lazy_index: lazy,
            path_length_sum: path_success,
        });
    }
    let team_rates: Vec<f64> = per_run.iter().map(|r| r.team_success).collect();
    let mut pooled = vec![Tally::default(); n];
    for r in &per_run {
        for (p, t) in pooled.iter_mut().zip(&r.per_agent) {
            p.attempts += t.attempts;
            p.successes += t.successes;
            p.collisions += t.collisions;
            p.timeouts += t.timeouts;
        }
    }
    let goals: u64 = pooled.iter().map(|t| t.successes).sum();
    let min_goals = pooled.iter().map(|t| t.successes).min().unwrap_or(0);
    let path_sum: f64 = per_run.iter().map(|r| r.path_length_sum).sum();
    Ok(EvalResult {
        map: opts.map.display().to_string(),
        start_set: sim_cfg.start_set.clone(),
        runs: opts.runs,
        steps_per_run: steps,
        median_team_success: median(&team_rates),
        team_success_per_run: team_rates,
        per_agent_success: pooled.iter().map(|t| t.success_rate()).collect(),
        collisions: pooled.iter().map(|t| t.collisions).sum(),
        collisions_per_run: per_run.iter().map(|r| r.team.collisions).collect(),
        goals,
        lazy_index: if goals == 0 {
            0.0
        } else {
            min_goals as f64 / goals as f64
        },
        mean_path_length: if goals == 0 {
            0.0
        } else {
            path_sum / goals as f64
        },
        policy_accepted: accepted,
        per_run,
    })
}

/// Finds the run directory and checkpoint directory from either.
pub fn locate_checkpoint(p: &Path) -> anyhow::Result<(RunDir, PathBuf)> {
    let run = if p.join("state.json").is_file() {
        RunDir::open(p.parent().unwrap_or(Path::new(".")))
    } else {
        RunDir::open(p)
    };
    let (dir, _) = run.read_checkpoint()?;
    Ok((run, dir))
}

/// `host-trainer eval`.
pub fn eval_command(
    checkpoint: &Path,
    opts: &EvalOptions,
    json: bool,
    plot: Option<&Path>,
) -> anyhow::Result<EvalResult> {
    let (run, dir) = locate_checkpoint(checkpoint)?;
    let cfg = ExperimentConfig::load(&run.config(), &[])?;
    let mut learner = make_learner(&cfg.learner, cfg.robots.count, cfg.run.seed)?;
    learner.load(&dir.join("learner"))?;
    let _ = parse_key; // the eval uses its own run id and key: robots here are fresh.
    let calib = Calibration::load(&dir.join(calibration::FILE))?;
    if calib.is_none() {
        eprintln!(
            "note: {} has no {}: calibrating the quantiser on observations recorded with the advisor",
            dir.display(),
            calibration::FILE
        );
    }
    let r = evaluate(
        learner.as_ref(),
        &cfg,
        opts,
        calib.as_ref().map(|c| c.samples()),
    )?;
    if let Some(p) = plot {
        let runs: Vec<(Vec<f64>, f64)> = r
            .per_run
            .iter()
            .map(|x| (x.per_agent_success.clone(), x.team_success))
            .collect();
        crate::plots::eval_box(p, &runs, &cfg.run.name)?;
    }
    print_result(&r, json)?;
    Ok(r)
}

/// Prints the result as one JSON object or as lines.
pub fn print_result(r: &EvalResult, json: bool) -> anyhow::Result<()> {
    if json {
        let mut v = serde_json::to_value(r)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("per_run");
        }
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "map {} (start set {:?}), {} runs of {} steps",
            r.map, r.start_set, r.runs, r.steps_per_run
        );
        println!(
            "median_team_success {:.3}  (per run {:?})",
            r.median_team_success, r.team_success_per_run
        );
        println!("per_agent_success {:?}", r.per_agent_success);
        println!(
            "collisions {}  goals {}  lazy_index {:.3}  mean_path_length {:.2} m",
            r.collisions, r.goals, r.lazy_index, r.mean_path_length
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even() {
        assert_eq!(median(&[0.3, 0.1, 0.2]), 0.2);
        assert_eq!(median(&[0.4, 0.1, 0.2, 0.3]), 0.25);
        assert_eq!(median(&[]), 0.0);
    }
}
