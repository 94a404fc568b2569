//! Prints a short trace of robots driven by agent-core (debugging aid).
use agent_core::{AgentConfig, Driver};
use sim_host::{map, Sim, SimConfig};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let driver = match args.get(1).map(|s| s.as_str()) {
        Some("scripted") => Driver::ScriptedGoToGoal,
        Some("policy") => Driver::Policy,
        _ => Driver::Advice,
    };
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200);
    let m = map::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml"))
        .unwrap();
    let a = AgentConfig {
        driver,
        ..AgentConfig::default()
    };
    let mut sim = Sim::new(&m, &SimConfig::default(), &a, 2, 1).unwrap();
    for t in 0..steps {
        let out = sim.step::<&[u8]>(&[]);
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
        if t % 10 == 0 || !out.events.is_empty() || (28..36).contains(&t) {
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
}
