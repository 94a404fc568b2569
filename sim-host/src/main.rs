//! The `sim-host` command line: bench, render, serve. See `docs/sim.md`.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use sim_host::{bench, map, SimConfig};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "sim-host", about = "The 2D multi-robot world of CMA-SA&CC")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Clone)]
struct MapArgs {
    /// A TOML map or a bare ROS map_server YAML.
    #[arg(long)]
    map: PathBuf,
    /// Repeat the map K x K times (scaling benchmarks keep the robot density).
    #[arg(long, default_value_t = 1)]
    tile: usize,
    /// Sim settings TOML (the `[sim]` keys at top level); defaults when absent.
    #[arg(long)]
    sim_config: Option<PathBuf>,
}

impl MapArgs {
    fn load(&self) -> Result<(map::Map, SimConfig)> {
        let m = map::load(&self.map)?;
        let m = if self.tile > 1 { m.tiled(self.tile) } else { m };
        let cfg = match &self.sim_config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("{}: cannot read", p.display()))?;
                toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
            }
            None => SimConfig::default(),
        };
        Ok((m, cfg))
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Agent-steps per second, physics only and with agent-core in the loop.
    Bench {
        #[command(flatten)]
        map: MapArgs,
        #[arg(long, default_value_t = 2)]
        agents: usize,
        #[arg(long, default_value_t = 20000)]
        steps: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Bench {
            map,
            agents,
            steps,
            seed,
            json,
        } => {
            let (m, cfg) = map.load()?;
            let r = bench::physics(&m, &cfg, agents, steps, seed)?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{r:#?}");
            }
        }
    }
    Ok(())
}
