//! The `sim-host` command line: bench, render, serve, generate. See `docs/sim.md`.
use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use sim_host::generate::{self, GenSpec, Kind};
use sim_host::serve::{self, Budget, Mode};
use sim_host::{bench, map, render, Sim, SimConfig, World};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use transport::{FrameRx, FrameTx};

#[derive(Parser)]
#[command(name = "sim-host", about = "The 2D multi-robot world of CMA-SA&CC")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Clone)]
struct WorldArgs {
    /// A TOML map or a bare ROS map_server YAML.
    #[arg(long)]
    map: PathBuf,
    /// Repeat the map K x K times (scaling benchmarks keep the robot density).
    #[arg(long, default_value_t = 1)]
    tile: usize,
    /// Sim settings TOML (the `[sim]` keys at top level); defaults when absent.
    #[arg(long)]
    sim_config: Option<PathBuf>,
    /// Start set of the map (name or index); overrides the sim config's.
    #[arg(long)]
    start_set: Option<String>,
    #[arg(long, default_value_t = 2)]
    agents: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn read_toml<T: serde::de::DeserializeOwned>(p: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
}

impl WorldArgs {
    fn load(&self) -> Result<(map::Map, SimConfig)> {
        let m = map::load(&self.map)?;
        let m = if self.tile > 1 { m.tiled(self.tile) } else { m };
        let mut cfg: SimConfig = match &self.sim_config {
            Some(p) => read_toml(p)?,
            None => SimConfig::default(),
        };
        if let Some(s) = &self.start_set {
            cfg.start_set = s.clone();
        }
        cfg.validate().map_err(anyhow::Error::msg)?;
        Ok((m, cfg))
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum ModeArg {
    Lockstep,
    Free,
}

#[derive(Clone, Copy, ValueEnum)]
enum DriverArg {
    /// No agents: the benchmark's fixed action pattern.
    Pattern,
    Scripted,
    Advice,
    Policy,
    /// The host-side ORCA baseline on the five actions.
    Orca,
    /// The host-side ORCA baseline with continuous unicycle commands.
    OrcaUnicycle,
}

#[derive(Subcommand)]
enum Cmd {
    /// Agent-steps per second: physics only, and with agent-core in the loop.
    Bench {
        #[command(flatten)]
        world: WorldArgs,
        #[arg(long, default_value_t = 20000)]
        steps: u64,
        /// Steps of the agent-core run (default: steps / 10).
        #[arg(long)]
        full_steps: Option<u64>,
        /// Runs of each measurement; the fastest is reported (shared machines).
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Draw the map, robots, goals and lidar rays into a PNG.
    Render {
        #[command(flatten)]
        world: WorldArgs,
        #[arg(long)]
        out: PathBuf,
        /// Steps to simulate before drawing.
        #[arg(long, default_value_t = 0)]
        steps: u64,
        #[arg(long, value_enum, default_value = "pattern")]
        driver: DriverArg,
        /// Largest image side in pixels.
        #[arg(long, default_value_t = 1000)]
        max_px: usize,
    },
    /// Write a generated world: a TOML map (.toml) or a ROS map_server YAML + PGM (.yaml).
    Generate {
        /// rooms, corridors, clutter, hall or mixed.
        #[arg(long)]
        kind: Kind,
        /// Width and height in metres, each from 4 to 30.
        #[arg(long, num_args = 2, value_names = ["W", "H"], required = true)]
        size: Vec<f32>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write a crowd scenario (walls, N start poses, a goal per robot) as a TOML map.
    Scenario {
        /// circle | doorway | corridor | hall | warehouse
        #[arg(long)]
        kind: sim_host::scenario::Kind,
        #[arg(long, default_value_t = 8)]
        agents: usize,
        /// Moves the random starts and goals of `hall` and `warehouse`.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the robots' side of a training run over iceoryx2.
    Serve {
        #[command(flatten)]
        world: WorldArgs,
        /// Run id, 1 to 16 hex digits (a trainer's `runs/<name>/run_id`): names the iceoryx2
        /// services (cma/<16 hex digits>/up, .../down) and is the envelope run id.
        #[arg(long)]
        run_id: String,
        #[arg(long, value_enum, default_value = "lockstep")]
        mode: ModeArg,
        /// Free-running: milliseconds per step (0: as fast as possible).
        #[arg(long, default_value_t = 250)]
        period_ms: u64,
        /// Stop after this many steps (default: run until Ctrl-C).
        #[arg(long)]
        steps: Option<u64>,
        /// agent-core settings TOML (AgentConfig keys at top level, its parts as tables: `[advice]`,
        /// `[shield]`, ...; the world's facts come from --sim-config).
        #[arg(long)]
        agent_config: Option<PathBuf>,
        /// File with the run's 256-bit key as 64 hex digits (every frame is authenticated
        /// under it, docs/wire.md); without one the robots can neither send nor take a frame.
        #[arg(long)]
        auth_key_file: Option<PathBuf>,
        /// Lockstep: seconds to wait for a trainer heartbeat.
        #[arg(long, default_value_t = 60)]
        trainer_timeout_s: u64,
        /// The carrier: `iceoryx2` (a trainer on this machine) or `zenoh` (a trainer on another
        /// machine, reached with --connect).
        #[arg(long, value_name = "iceoryx2|zenoh", default_value = "iceoryx2", value_parser = ["iceoryx2", "zenoh"])]
        transport: String,
        /// Zenoh: the trainer's endpoint, `tcp/<address>:<port>` (its run.zenoh_listen).
        #[arg(long, value_name = "tcp/ADDR:PORT")]
        connect: Option<String>,
        /// Zenoh: this robot host's name, one of the trainer's run.robot_hosts.
        #[arg(long, default_value = "h0")]
        host: String,
        /// The robots whose frames this host sends, `A..B` (B exclusive; default all). The whole
        /// world is simulated either way (docs/sim.md, "Several robot hosts").
        #[arg(long, value_name = "A..B")]
        robots: Option<String>,
    },
}

/// Reads `--robots A..B` (robot ids A to B-1) against the world's robot count.
fn parse_robots(s: &str, count: usize) -> anyhow::Result<std::ops::Range<u16>> {
    let accepted = format!("expected A..B with 0 <= A < B <= {count} (--agents), e.g. 0..2");
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| anyhow::anyhow!("--robots {s:?}: {accepted}"))?;
    match (a.trim().parse::<u16>(), b.trim().parse::<u16>()) {
        (Ok(a), Ok(b)) if a < b && b as usize <= count => Ok(a..b),
        _ => bail!("--robots {s:?}: {accepted}"),
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn read_key(p: &Path) -> Result<shared::AuthKey> {
    let text =
        std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
    let hex = text.trim();
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        bail!(
            "{}: expected 64 hex digits (a 256-bit key), got {} characters",
            p.display(),
            hex.len()
        );
    }
    let mut k = [0u8; 32];
    for (i, b) in k.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)?;
    }
    Ok(shared::AuthKey::new(k))
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Bench {
            world,
            steps,
            full_steps,
            repeat,
            json,
        } => {
            let (m, cfg) = world.load()?;
            let mut r = bench::physics(&m, &cfg, world.agents, steps, world.seed, repeat)?;
            let fs = full_steps.unwrap_or((steps / 10).max(1));
            let (per_s, ns) = bench::full(
                &m,
                &cfg,
                &agent_core::AgentConfig::default(),
                world.agents,
                fs,
                world.seed,
                repeat,
            )?;
            r.agent_steps_per_s_full = Some(per_s);
            r.ns_per_agent_step_full = Some(ns);
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{r:#?}");
            }
        }
        Cmd::Render {
            world,
            out,
            steps,
            driver,
            max_px,
        } => {
            let (m, cfg) = world.load()?;
            let drv = match driver {
                DriverArg::Pattern => None,
                DriverArg::Scripted => Some(agent_core::Driver::ScriptedGoToGoal),
                DriverArg::Advice => Some(agent_core::Driver::Advice),
                DriverArg::Policy => Some(agent_core::Driver::Policy),
                DriverArg::Orca => Some(agent_core::Driver::Orca),
                DriverArg::OrcaUnicycle => Some(agent_core::Driver::OrcaUnicycle),
            };
            let img = match drv {
                None => {
                    let mut w = World::new(&m, &cfg, world.agents, world.seed)?;
                    let mut ev = Vec::new();
                    for t in 0..steps {
                        let a: Vec<u8> = (0..world.agents)
                            .map(|i| sim_host::world::pattern_action(t, i))
                            .collect();
                        w.step(&a, &mut ev);
                    }
                    render::draw(&m, Some(&w), max_px)
                }
                Some(d) => {
                    let a = agent_core::AgentConfig {
                        driver: d,
                        auth_key: Some(sim_host::standalone_key()),
                        ..Default::default()
                    };
                    let mut sim = Sim::new(&m, &cfg, &a, world.agents, world.seed)?;
                    for _ in 0..steps {
                        sim.step::<&[u8]>(&[]);
                    }
                    render::draw(&m, Some(sim.world()), max_px)
                }
            };
            img.save_png(&out)
                .with_context(|| format!("{}: cannot write", out.display()))?;
            println!(
                "wrote {} ({} x {} px)",
                out.display(),
                img.width,
                img.height
            );
        }
        Cmd::Generate {
            kind,
            size,
            seed,
            out,
        } => {
            let spec = GenSpec {
                kind,
                width: size[0],
                height: size[1],
                seed,
            };
            let g = generate::generate(&spec).map_err(|e| match e {
                generate::GenError::Size { .. } => anyhow::anyhow!("--size: {e}"),
                e => e.into(),
            })?;
            for f in g.write(&out)? {
                println!("wrote {}", f.display());
            }
        }
        Cmd::Scenario {
            kind,
            agents,
            seed,
            out,
        } => {
            let text =
                sim_host::scenario::generate(kind, agents, seed).map_err(anyhow::Error::msg)?;
            sim_host::atomic::write_atomic(&out, text.as_bytes())
                .with_context(|| format!("{}: cannot write", out.display()))?;
            println!("wrote {} ({} {agents} robots)", out.display(), kind.name());
        }
        Cmd::Serve {
            world,
            run_id,
            mode,
            period_ms,
            steps,
            agent_config,
            auth_key_file,
            trainer_timeout_s,
            transport: carrier,
            connect,
            host,
            robots,
        } => {
            let (m, cfg) = world.load()?;
            let mut a: agent_core::AgentConfig = match &agent_config {
                Some(p) => {
                    let t: toml::Table = read_toml(p)?;
                    sim_host::config::check_agent_table(&t, "agent")
                        .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
                    read_toml(p)?
                }
                None => agent_core::AgentConfig::default(),
            };
            let id =
                transport::run_id::parse(&run_id).map_err(|e| anyhow::anyhow!("--run-id {e}"))?;
            a.run_id = id;
            if let Some(p) = &auth_key_file {
                a.auth_key = Some(read_key(p)?);
            }
            let mut sim = Sim::new(&m, &cfg, &a, world.agents, world.seed)?;
            let own = match &robots {
                Some(r) => Some(parse_robots(r, world.agents)?),
                None => None,
            };
            let service = transport::run_id::format(id);
            let (mut tx, mut rx): (Box<dyn FrameTx>, Box<dyn FrameRx>) = match carrier.as_str() {
                "zenoh" => {
                    let ep = connect.ok_or_else(|| {
                        anyhow::anyhow!(
                            "--transport zenoh needs --connect tcp/<address>:<port> (the trainer's run.zenoh_listen)"
                        )
                    })?;
                    transport::zenoh::check_endpoint(&ep)
                        .map_err(|m| anyhow::anyhow!("--connect: {m}"))?;
                    transport::zenoh::check_host(&host)
                        .map_err(|m| anyhow::anyhow!("--host: {m}"))?;
                    let zcfg = transport::zenoh::ZenohConfig::new(
                        transport::zenoh::Endpoint::Connect(ep),
                        &host,
                    );
                    let (tx, rx) =
                        transport::zenoh::open_side(&service, transport::iox2::Side::Sim, &zcfg)?;
                    tx.wait_for_peer(Duration::from_secs(trainer_timeout_s))
                        .context("waiting for the trainer to subscribe")?;
                    (Box::new(tx), Box::new(rx.end_when_peer_gone()))
                }
                _ => {
                    if connect.is_some() {
                        bail!("--connect is for --transport zenoh (iceoryx2 needs no endpoint)");
                    }
                    transport::iox2::quiet_logs();
                    let (tx, rx) = transport::iox2::open_sim_side(&service)?;
                    // The services keep no history: wait until the trainer listens.
                    tx.wait_for_peer(Duration::from_secs(trainer_timeout_s))
                        .context("waiting for the trainer to subscribe")?;
                    (Box::new(tx), Box::new(rx))
                }
            };
            // Ctrl-C / SIGTERM (iceoryx2 nodes leave signal handling to the process).
            let flag = transport::process::stop_flag().map_err(anyhow::Error::msg)?;
            let stop: serve::StopCheck = Arc::new(move || flag.is_set());
            let mode = match mode {
                ModeArg::Lockstep => Mode::Lockstep,
                ModeArg::Free => Mode::FreeRunning {
                    period: Duration::from_millis(period_ms),
                },
            };
            let budget = Budget {
                steps,
                wall: None,
                trainer_timeout: Some(Duration::from_secs(trainer_timeout_s)),
                stop: Some(stop),
                own_robots: own,
                // A robot host of a Zenoh run starts at the trainer's step (0, or where a running
                // run is when it rejoins).
                join: carrier == "zenoh",
            };
            let stats = serve::run(&mut sim, tx.as_mut(), rx.as_mut(), mode, &budget)?;
            println!("{}", serde_json::to_string(&stats)?);
        }
    }
    Ok(())
}
