//! `host-trainer`: the cloud's command line. See `docs/trainer.md`.
//!
//! - `train --config PATH [--budget-minutes M] [--resume] [--name N]`: trains, evaluates, writes the report;
//! - `eval --checkpoint DIR --map PATH [--start-set K] --runs 5 --minutes 5 [--agents N]
//!   [--driver policy|advice|random|orca|orca-unicycle] [--attempt-limit fixed|path] [--use-checkpoint best|last]
//!   [--json]`: the paper's test protocol;
//! - `bench [--json]`: learner update throughput;
//! - `bench-transport [--json]`: shared-memory transport latency and throughput;
//! - `export-map --run DIR [--out DIR]`: the Phase 1 map as ROS map_server YAML + PGM;
//! - `experiment paper|ablations|scaling|transfer [--quick] [--seeds N] [--budget-minutes M] [--out DIR]`:
//!   the paper's experiments as child `train`/`eval` processes, one report (docs/experiments.md).

mod experiment;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "host-trainer",
    version,
    about = "The cloud of CMA-SA&CC: train, evaluate, benchmark"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Train on a map (Algorithm 2), then evaluate and write plots and summary into runs/<name>/.
    Train {
        /// Experiment TOML (configs/env1.toml, configs/env2.toml).
        #[arg(long)]
        config: PathBuf,
        /// Wall-clock training budget in minutes of this invocation (overrides
        /// run.budget_minutes; a --resume trains this long again).
        #[arg(long)]
        budget_minutes: Option<f64>,
        /// Stop after this many environment steps of this invocation (overrides
        /// run.budget_steps; a --resume adds this many to the checkpoint's).
        #[arg(long)]
        steps: Option<u64>,
        /// Run name (overrides run.name): the directory runs/<name>/.
        #[arg(long)]
        name: Option<String>,
        /// Seed (overrides run.seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Continue runs/<name>/ from its checkpoint (learner with optimiser state, map, metrics position).
        #[arg(long)]
        resume: bool,
        /// Run the sim on a thread of this process instead of a `sim-host serve` child process.
        #[arg(long)]
        in_process: bool,
        /// The carrier to the robots' side (overrides run.transport): `iceoryx2` (a sim child
        /// process on this machine) or `zenoh` (robot hosts started by hand connect over TCP).
        #[arg(long, value_name = "iceoryx2|zenoh", value_parser = ["iceoryx2", "zenoh"])]
        transport: Option<String>,
        /// Zenoh: the endpoint to listen on, `tcp/<address>:<port>` (overrides run.zenoh_listen).
        #[arg(long, value_name = "tcp/ADDR:PORT")]
        listen: Option<String>,
        /// Zenoh: the robot hosts to wait for, comma-separated (overrides run.robot_hosts).
        #[arg(long, value_name = "NAME,NAME", value_delimiter = ',')]
        hosts: Vec<String>,
        /// Skip the evaluation at the end.
        #[arg(long)]
        no_eval: bool,
        /// `on`: send the map file's geometry to the robots as the known map and plan over it
        /// (overrides map.prior; docs/trainer.md); `off`: the learned Phase 1 map (the paper).
        #[arg(long, value_name = "on|off", value_parser = on_off)]
        prior_map: Option<bool>,
        /// Fine-tune: start the learner from a trained model (e.g. models/general, a run or
        /// checkpoint directory) instead of fresh networks (overrides run.init_from).
        #[arg(long, value_name = "DIR")]
        init_from: Option<PathBuf>,
        /// Any config value, `section.key=value` (repeatable), e.g. `--set learner.algorithm=stapp`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Evaluate a checkpoint with the paper's protocol (frozen quantised policy, no exploration,
    /// random goals, runs of 1200 steps of 0.25 s); prints the results.
    Eval {
        /// A checkpoint directory (runs/<name>/checkpoint) or a run directory.
        #[arg(long)]
        checkpoint: PathBuf,
        /// For a run directory: `best` (checkpoint-best/, the best validation score; the last
        /// checkpoint when the run has none) or `last` (checkpoint/).
        #[arg(long, default_value = "best")]
        use_checkpoint: host_trainer::config::CheckpointChoice,
        /// Map to evaluate on (any map; also one the policy was not trained on).
        #[arg(long)]
        map: PathBuf,
        /// Start set of the map: name or index (default: the run's).
        #[arg(long)]
        start_set: Option<String>,
        #[arg(long, default_value_t = 5)]
        runs: u32,
        #[arg(long, default_value_t = 5.0)]
        minutes: f64,
        /// Seed of run 0's draws; run k uses seed + k, so two tests whose seeds differ by less
        /// than --runs share runs (default: the run's seed + 1000).
        #[arg(long)]
        seed: Option<u64>,
        /// What the 500-step limit counts from: `attempt` (each goal attempt; the paper's tests
        /// are continuous runs) or `episode` (500-step episodes, the training rule; docs/sim.md).
        #[arg(long, default_value = "attempt")]
        limit_from: sim_host::episode::LimitFrom,
        /// Robots in the test (default: the run's robots.count); a shared policy runs on any
        /// number, a per-robot learner (STAPP) on at most the number it was trained for.
        #[arg(long)]
        agents: Option<usize>,
        /// What drives the robots: `policy` (the learned policy), `advice` (its self-advice
        /// alone), `random` (a uniformly random action every step), `orca` (the ORCA
        /// baseline, computed by the sim, on the five actions) or `orca-unicycle` (the same
        /// ORCA with continuous unicycle commands, stopping included); same goals and seeds.
        #[arg(long, default_value = "policy")]
        driver: host_trainer::eval::EvalDriver,
        /// Step limit of each goal attempt: `fixed` (500 steps, the paper's) or `path` (scaled
        /// with the shortest free path to the goal beyond 18.75 m; docs/sim.md). Default: the
        /// run's sim.attempt_limit.
        #[arg(long)]
        attempt_limit: Option<sim_host::episode::AttemptLimit>,
        /// `on`: send the evaluation map to the robots as the known map and plan over it;
        /// `off`: no map (default: the run's map.prior).
        #[arg(long, value_name = "on|off", value_parser = on_off)]
        prior_map: Option<bool>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Also write the box plot here (PNG).
        #[arg(long)]
        plot: Option<PathBuf>,
        /// A value of the run's config changed for this test, `section.key=value`
        /// (repeatable), e.g. `--set agent.shield.pass_straight=true`; the learned weights stay.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Pictures of the first run after these steps, comma-separated (0 = the start; a step
        /// is 0.25 s): the map, the robots, their goals and lidar rays, as `step-<k>.png`.
        #[arg(long, value_delimiter = ',', value_name = "STEPS")]
        snapshot: Vec<u32>,
        /// Where `--snapshot` writes its pictures (created when missing).
        #[arg(long, default_value = "snapshots")]
        snapshot_dir: PathBuf,
    },
    /// Learner throughput: updates_per_s for each learner at the default batch.
    Bench {
        #[arg(long)]
        json: bool,
        /// Robot counts to measure, comma-separated (default 2), e.g. `--robots 2,4,8,16`
        #[arg(long, value_delimiter = ',')]
        robots: Vec<usize>,
    },
    /// Transport benchmark: p50/p99 latency and samples/s over iceoryx2, vs UDS and raw.
    BenchTransport {
        #[arg(long)]
        json: bool,
    },
    /// The paper's experiments (docs/experiments.md): trains every variant of a plan
    /// (configs/experiments/<kind>.toml) as a child `train`, tests it with `eval`, writes
    /// results.json, report.md and figures into --out (default experiments/<kind>[-quick]).
    Experiment(experiment::Options),
    /// The robots' process of a two-process run (started by `train`; not for direct use).
    #[command(hide = true)]
    SimServe {
        #[arg(long)]
        run: PathBuf,
        /// A robot host of a Zenoh run: the trainer's endpoint, `tcp/<address>:<port>` (its
        /// `run.zenoh_listen`); without it the sim talks iceoryx2 to a trainer on this machine.
        #[arg(long, value_name = "tcp/ADDR:PORT")]
        connect: Option<String>,
        /// With --connect: this host's name, one of the trainer's `run.robot_hosts`.
        #[arg(long, requires = "connect")]
        host: Option<String>,
        /// With --connect: the robots whose frames this host sends, `A..B` (B exclusive; default
        /// all). The hosts of a run must own every robot exactly once between them.
        #[arg(long, requires = "connect", value_name = "A..B")]
        robots: Option<String>,
        /// With --connect tls/..: the run's CA certificate (PEM), which signed the trainer's.
        #[arg(long, requires_all = ["connect", "tls_cert", "tls_key"], value_name = "FILE")]
        tls_ca: Option<PathBuf>,
        /// With --connect tls/..: this host's certificate (PEM, signed by the run's CA).
        #[arg(long, requires = "tls_ca", value_name = "FILE")]
        tls_cert: Option<PathBuf>,
        /// With --connect tls/..: this host's private key (PEM, readable by its owner only).
        #[arg(long, requires = "tls_ca", value_name = "FILE")]
        tls_key: Option<PathBuf>,
    },
    /// Writes a run's Phase 1 map as ROS map_server YAML + PGM.
    ExportMap {
        /// Run directory (runs/<name>) or checkpoint directory.
        #[arg(long)]
        run: PathBuf,
        /// Output directory (default: the run directory); files map.yaml + map.pgm.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// `on` / `off` (also `true` / `false`).
fn on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" | "true" => Ok(true),
        "off" | "false" => Ok(false),
        _ => Err(format!("{s:?}: accepted are on and off")),
    }
}

/// `sim-serve`: checks the robot-host flags, then serves.
fn sim_serve(
    run: &std::path::Path,
    connect: Option<String>,
    host: Option<String>,
    robots: Option<String>,
    tls: Option<transport::zenoh::TlsFiles>,
) -> anyhow::Result<()> {
    let remote = match connect {
        None => None,
        Some(connect) => {
            let host = host.ok_or_else(|| {
                anyhow::anyhow!(
                    "--connect needs --host NAME (one of the trainer's run.robot_hosts)"
                )
            })?;
            let robots = match robots {
                Some(r) => {
                    let cfg = host_trainer::config::ExperimentConfig::load(
                        &host_trainer::run_dir::RunDir::open(run).config(),
                        &[],
                    )?;
                    Some(host_trainer::launch::parse_robots(&r, cfg.robots.count)?)
                }
                None => None,
            };
            Some(host_trainer::launch::RobotHost {
                connect,
                host,
                robots,
                tls,
            })
        }
    };
    host_trainer::launch::sim_serve_command(run, remote)
}

fn main() -> ExitCode {
    // The transport benchmark re-runs this executable as its second process.
    transport_bench::maybe_run_child();
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Train {
            config,
            budget_minutes,
            steps,
            name,
            seed,
            resume,
            in_process,
            transport,
            listen,
            hosts,
            no_eval,
            prior_map,
            init_from,
            sets,
        } => {
            let mut sets = sets;
            if let Some(m) = budget_minutes {
                sets.push(format!("run.budget_minutes={m}"));
            }
            if let Some(s) = steps {
                sets.push(format!("run.budget_steps={s}"));
            }
            if let Some(n) = name {
                sets.push(format!("run.name=\"{n}\""));
            }
            if let Some(s) = seed {
                sets.push(format!("run.seed={s}"));
            }
            if in_process {
                sets.push("run.process=\"in-process\"".into());
            }
            if let Some(t) = transport {
                sets.push(format!("run.transport={t:?}"));
            }
            if let Some(l) = listen {
                sets.push(format!("run.zenoh_listen={l:?}"));
            }
            if !hosts.is_empty() {
                sets.push(format!("run.robot_hosts={hosts:?}"));
            }
            if no_eval {
                sets.push("run.eval_at_end=false".into());
            }
            if let Some(p) = prior_map {
                sets.push(format!("map.prior={p}"));
            }
            if let Some(d) = &init_from {
                let d = d.display().to_string().replace('\\', "/");
                sets.push(format!("run.init_from={d:?}"));
            }
            match init_from.filter(|d| !d.is_dir()) {
                Some(d) => Err(anyhow::anyhow!(
                    "--init-from {}: no such directory (a run directory such as models/general, \
                     or a checkpoint directory)",
                    d.display()
                )),
                None => host_trainer::launch::train_command(&config, &sets, resume).map(|_| ()),
            }
        }
        Cmd::Eval {
            checkpoint,
            use_checkpoint,
            map,
            start_set,
            runs,
            minutes,
            seed,
            limit_from,
            agents,
            driver,
            attempt_limit,
            prior_map,
            json,
            plot,
            sets,
            snapshot,
            snapshot_dir,
        } => {
            let opts = host_trainer::eval::EvalOptions {
                map,
                start_set,
                runs,
                minutes,
                seed,
                limit_from,
                agents,
                driver,
                attempt_limit,
                prior_map,
                snapshots: (!snapshot.is_empty()).then_some(host_trainer::eval::Snapshots {
                    steps: snapshot,
                    dir: snapshot_dir,
                }),
            };
            host_trainer::eval::eval_command(
                &checkpoint,
                use_checkpoint,
                &sets,
                &opts,
                json,
                plot.as_deref(),
            )
            .map(|_| ())
        }
        Cmd::Bench { json, robots } => host_trainer::bench::run_bench(json, &robots).map(|_| ()),
        Cmd::BenchTransport { json } => transport_bench::run_bench_transport(json).map(|_| ()),
        Cmd::Experiment(opts) => experiment::run(&opts),
        Cmd::SimServe {
            run,
            connect,
            host,
            robots,
            tls_ca,
            tls_cert,
            tls_key,
        } => {
            let tls = match (tls_ca, tls_cert, tls_key) {
                (Some(ca), Some(cert), Some(key)) => {
                    Some(transport::zenoh::TlsFiles { ca, cert, key })
                }
                _ => None,
            };
            sim_serve(&run, connect, host, robots, tls)
        }
        Cmd::ExportMap { run, out } => {
            host_trainer::launch::export_map_command(&run, out.as_deref())
        }
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
