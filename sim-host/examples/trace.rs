//! Prints a short trace of robots driven by agent-core (debugging aid).
//!
//! `cargo run --release -p sim-host --example trace -- [advice|scripted|policy] [STEPS] [MAP] [START_SET]`
//! Env: `RANGES=1` prints the beams of steps 28..36; `DEBUG=1` prints every step of robot 0 with its
//! self-advice state, clearance to the nearest wall and the inflated patch around it.
use agent_core::{AgentConfig, Driver};
use sim_host::geometry::v2;
use sim_host::{map, Sim, SimConfig};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let driver = match args.get(1).map(|s| s.as_str()) {
        Some("scripted") => Driver::ScriptedGoToGoal,
        Some("policy") => Driver::Policy,
        _ => Driver::Advice,
    };
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let map_path = args
        .get(3)
        .map(|p| root.join(p))
        .unwrap_or_else(|| root.join("maps/env1.toml"));
    let m = map::load(&map_path).unwrap();
    let mut a = AgentConfig {
        driver,
        auth_key: Some(sim_host::standalone_key()),
        ..AgentConfig::default()
    };
    if std::env::var("PAPER_ADVICE").is_ok() {
        // The reference behaviour: centre-to-centre inflation, three-beam line test, A* every step.
        a.map.inflate_from_edge = false;
        a.advice.line_clearance_m = 0.0;
        a.advice.clearance_m = 0.0;
        a.advice.replan_every = 1;
        a.collision.wall_clearance_m = 0.0; // the paper's collision controller
    }
    let sc = SimConfig {
        start_set: args.get(4).cloned().unwrap_or_default(),
        ..SimConfig::default()
    };
    let debug = std::env::var("DEBUG").is_ok();
    let mut sim = Sim::new(&m, &sc, &a, 2, 1).unwrap();
    let mut collisions = 0;
    let mut goals = 0;
    for t in 0..steps {
        let out = sim.step::<&[u8]>(&[]);
        for e in &out.events {
            match e.kind {
                sim_host::EventKind::Collision => {
                    collisions += 1;
                    if std::env::var("COLLISIONS").is_ok() {
                        let i = e.robot as usize;
                        let rr = &sim.world().robots()[i];
                        let others: Vec<_> = (0..sim.n_robots())
                            .filter(|j| *j != i)
                            .map(|j| {
                                let o = &sim.world().robots()[j].pose;
                                ((o.x - rr.pose.x).powi(2) + (o.y - rr.pose.y).powi(2)).sqrt()
                            })
                            .collect();
                        println!(
                            "collision t={t} robot {i} src={:?} state={:?} (pose after reset) others at {others:?}",
                            sim.last_results()[i].map(|r| r.source),
                            sim.agents()[i].self_advice().state
                        );
                    }
                }
                sim_host::EventKind::Goal => goals += 1,
                _ => {}
            }
        }
        let r = &sim.world().robots()[0];
        let res = sim.last_results()[0].unwrap();
        if std::env::var("RANGES").is_ok() && (28..36).contains(&t) {
            let s = sim.world().sensed(0);
            println!(
                "  ranges {:?}",
                s.ranges
                    .iter()
                    .map(|r| (r * 100.0).round() / 100.0)
                    .collect::<Vec<_>>()
            );
        }
        if debug {
            let sa = sim.agents()[0].self_advice();
            let clear = m.clearance(v2(r.pose.x, r.pose.y));
            println!(
                "t={t} r0=({:.3},{:.3},{:.2}) clear={clear:.3} act={} state={:?} plan_ok={}",
                r.pose.x, r.pose.y, r.pose.yaw, res.action, sa.state, sa.last_plan_ok
            );
        } else if t % 10 == 0 || !out.events.is_empty() || (28..36).contains(&t) {
            println!(
                "t={t} r0=({:.2},{:.2},{:.2}) goal=({:.1},{:.1}) act={} src={:?} cc={} ev={:?}",
                r.pose.x,
                r.pose.y,
                r.pose.yaw,
                r.goal.x,
                r.goal.y,
                res.action,
                res.source,
                res.cc_triggered,
                out.events
            );
        }
    }
    println!("collisions {collisions} goals {goals} in {steps} steps");
}
