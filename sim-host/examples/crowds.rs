//! Crowd scenarios under one driver: per scenario and robot count, collisions, robots that reached
//! their goal, and the step by which the last one did (docs/sim.md, "Crowd scenarios").
//!
//! `cargo run --release -p sim-host --example crowds -- [orca|orca-unicycle|scripted-cc|advice] [MAX_STEPS] [SEEDS]`
//! (`scripted-cc`: agent-core's go-to-goal driver with the Phase 3 collision controller.)
use agent_core::{AdviceConfig, AgentConfig, Driver, ExploreConfig};
use sim_host::scenario::{self, Kind};
use sim_host::{EventKind, Sim, SimConfig};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map(String::as_str).unwrap_or("orca");
    let max_steps: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2000);
    let seeds: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let agent = match which {
        "orca" | "orca-unicycle" => AgentConfig {
            driver: if which == "orca" {
                Driver::Orca
            } else {
                Driver::OrcaUnicycle
            },
            advice: AdviceConfig::OFF,
            ..AgentConfig::default()
        },
        "scripted-cc" => AgentConfig {
            driver: Driver::ScriptedGoToGoal,
            advice: AdviceConfig::OFF,
            ..AgentConfig::default()
        },
        "advice" => AgentConfig {
            driver: Driver::Advice,
            ..AgentConfig::default()
        },
        other => {
            eprintln!("unknown driver {other:?}: orca, orca-unicycle, scripted-cc or advice");
            std::process::exit(2);
        }
    };
    let agent = AgentConfig {
        explore: ExploreConfig {
            on: false,
            ..agent.explore
        },
        ..agent
    };
    let cfg = SimConfig {
        episode_steps: max_steps as u32 + 1,
        ..SimConfig::default()
    };
    println!("| scenario | robots | seeds | collisions | of them with a wall | reached | last arrival (step) |");
    println!("|---|---|---|---|---|---|---|");
    for kind in Kind::ALL {
        for n in [4usize, 8, 16, 32, 64] {
            let (mut coll, mut wall, mut reached, mut last) = (0usize, 0usize, 0usize, 0u64);
            for seed in 1..=seeds {
                let text = scenario::generate(kind, n, seed).expect("scenario");
                let map = sim_host::map::toml_format::parse(Path::new("s.toml"), &text)
                    .expect("scenario loads");
                let mut sim = Sim::new(&map, &cfg, &agent, n, seed).expect("sim");
                let mut first = vec![None; n];
                for _ in 0..max_steps {
                    let out = sim.step::<&[u8]>(&[]);
                    for e in &out.events {
                        match e.kind {
                            EventKind::Collision => {
                                coll += 1;
                                wall += e.contact.is_some_and(|c| c.wall) as usize;
                            }
                            EventKind::Goal => {
                                first[e.robot as usize].get_or_insert(e.step);
                            }
                            EventKind::Timeout => {}
                        }
                    }
                    if first.iter().all(|g: &Option<u64>| g.is_some()) {
                        break;
                    }
                }
                reached += first.iter().flatten().count();
                last = last.max(first.iter().flatten().copied().max().unwrap_or(0));
            }
            let total = n * seeds as usize;
            let last = if reached == total {
                last.to_string()
            } else {
                format!("not all within {max_steps}")
            };
            println!(
                "| {} | {n} | {seeds} | {coll} | {wall} | {reached}/{total} | {last} |",
                kind.name()
            );
        }
    }
}
