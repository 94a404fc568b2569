//! `sim-host bench`: agent-steps per second of the world alone (physics, lidar,
//! collision, episodes; a fixed action pattern, no policy) and with agent-core
//! in the loop. One thread; run in release mode.

use crate::map::Map;
use crate::world::{pattern_action, World, WorldError};
use crate::SimConfig;
use serde::Serialize;
use std::time::Instant;

/// CPU time of the calling thread (s): the bench's figure, so that other load on
/// the machine does not count against the sim. Wall time is reported beside it.
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub map: String,
    pub agents: usize,
    pub steps: u64,
    /// Physics + lidar + collision per robot-step, no policy (per CPU second of one thread).
    pub agent_steps_per_s: f64,
    /// The same per wall-clock second (lower when the machine is shared).
    pub agent_steps_per_s_wall: f64,
    pub ns_per_agent_step: f64,
    /// With agent-core choosing every action (None when not measured).
    pub agent_steps_per_s_full: Option<f64>,
    pub ns_per_agent_step_full: Option<f64>,
    pub collisions: usize,
    pub goals: usize,
}

/// Times `steps` world steps of `n` robots driven by [`pattern_action`], `repeat`
/// times over (the same trajectory each time), and reports the fastest run: on a
/// shared machine the minimum is the figure least disturbed by other load.
pub fn physics(
    map: &Map,
    cfg: &SimConfig,
    n: usize,
    steps: u64,
    seed: u64,
    repeat: usize,
) -> Result<BenchReport, WorldError> {
    let mut best = physics_once(map, cfg, n, steps, seed)?;
    for _ in 1..repeat.max(1) {
        let r = physics_once(map, cfg, n, steps, seed)?;
        if r.ns_per_agent_step < best.ns_per_agent_step {
            best = r;
        }
    }
    Ok(best)
}

fn physics_once(
    map: &Map,
    cfg: &SimConfig,
    n: usize,
    steps: u64,
    seed: u64,
) -> Result<BenchReport, WorldError> {
    let mut w = World::new(map, cfg, n, seed)?;
    let mut actions = vec![2u8; n];
    let mut ev = Vec::with_capacity(1024);
    // Warm-up (caches, branch predictors), not timed.
    for t in 0..steps.min(50) {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = pattern_action(t, i);
        }
        w.step(&actions, &mut ev);
    }
    ev.clear();
    let t0 = Instant::now();
    let c0 = thread_cpu_s();
    for t in 0..steps {
        for (i, a) in actions.iter_mut().enumerate() {
            *a = pattern_action(t, i);
        }
        w.step(&actions, &mut ev);
        if ev.len() > 100_000 {
            ev.clear();
        }
    }
    let cpu = thread_cpu_s() - c0;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = if cpu > 0.0 { cpu } else { wall };
    let agent_steps = (n as u64 * steps) as f64;
    Ok(BenchReport {
        map: map.name.clone(),
        agents: n,
        steps,
        agent_steps_per_s: agent_steps / cpu,
        agent_steps_per_s_wall: agent_steps / wall,
        ns_per_agent_step: cpu * 1e9 / agent_steps,
        agent_steps_per_s_full: None,
        ns_per_agent_step_full: None,
        collisions: ev
            .iter()
            .filter(|e| e.kind == crate::EventKind::Collision)
            .count(),
        goals: ev
            .iter()
            .filter(|e| e.kind == crate::EventKind::Goal)
            .count(),
    })
}

/// Times `steps` steps of `n` robots with agent-core choosing every action
/// (`agent` config; no trainer, so the policy driver falls back to self-advice).
pub fn full(
    map: &Map,
    cfg: &SimConfig,
    agent: &agent_core::AgentConfig,
    n: usize,
    steps: u64,
    seed: u64,
    repeat: usize,
) -> Result<(f64, f64), WorldError> {
    let none: [&[u8]; 0] = [];
    let mut best = f64::INFINITY;
    // Robots without a key send nothing; the bench measures them with their radio and uplink.
    let mut keyed = *agent;
    keyed.auth_key = keyed.auth_key.or_else(|| Some(crate::standalone_key()));
    let agent = &keyed;
    for _ in 0..repeat.max(1) {
        let mut sim = crate::Sim::new(map, cfg, agent, n, seed)?;
        let mut out = crate::StepOutput::default();
        for _ in 0..steps.min(20) {
            sim.step_into(&none, &mut out);
        }
        let t0 = Instant::now();
        let c0 = thread_cpu_s();
        for _ in 0..steps {
            sim.step_into(&none, &mut out);
        }
        let cpu = thread_cpu_s() - c0;
        best = best.min(if cpu > 0.0 {
            cpu
        } else {
            t0.elapsed().as_secs_f64()
        });
    }
    let agent_steps = (n as u64 * steps) as f64;
    Ok((agent_steps / best, best * 1e9 / agent_steps))
}
