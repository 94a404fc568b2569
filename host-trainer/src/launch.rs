//! `host-trainer train`: sets up the run directory, starts the sim (a `sim-host serve` child
//! process over iceoryx2, or a thread over `transport::mem_pair()`), runs the [`Trainer`], and at
//! the end evaluates and writes plots and `summary.json`. Also `export-map`.

use crate::config::{ExperimentConfig, Mode, Process, TransportKind};
use crate::eval::EvalOptions;
use crate::hosts::HostsRx;
use crate::plots::{self, MapOutline};
use crate::run_dir::{write_atomic, RunDir};
use crate::trainer::{Link, StopReason, ThreadRx, Trainer};
use anyhow::Context;
use shared::AuthKey;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use transport::{FrameRx, FrameTx};

/// What `train` returns (also written to summary.json).
#[derive(Debug)]
pub struct TrainOutcome {
    pub run: RunDir,
    pub stop: StopReason,
    pub summary: serde_json::Value,
}

/// The run id: a random u64 kept in `runs/<name>/run_id` (`transport::run_id`'s written form),
/// so a resumed trainer talks to the same services and signs with the same key.
fn run_id_or_create(run: &RunDir) -> anyhow::Result<u64> {
    let p = run.root.join("run_id");
    if let Ok(s) = std::fs::read_to_string(&p) {
        return transport::run_id::parse(&s).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()));
    }
    let mut b = [0u8; 8];
    use std::io::Read;
    std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut b))?;
    let id = u64::from_le_bytes(b) | 1;
    write_atomic(
        &p,
        format!("{}\n", transport::run_id::format(id)).as_bytes(),
    )?;
    Ok(id)
}

/// Resolves the config: the file with the CLI overrides; on `--resume`, the run's saved config
/// with the same overrides (so a resumed run keeps its hyperparameters).
pub fn resolve_config(
    config: &Path,
    sets: &[String],
    resume: bool,
) -> anyhow::Result<(ExperimentConfig, RunDir)> {
    let cfg = ExperimentConfig::load(config, sets)?;
    trains(&cfg, config)?;
    let run = RunDir::create(&cfg.run.runs_dir, &cfg.run.name)?;
    if resume {
        anyhow::ensure!(
            run.has_checkpoint(),
            "--resume: {} has no checkpoint (train without --resume first)",
            run.root.display()
        );
        let mut saved = ExperimentConfig::load(&run.config(), sets)?;
        trains(&saved, &run.config())?;
        // The saved map path is already resolved.
        saved.run.runs_dir = cfg.run.runs_dir.clone();
        return Ok((saved, run));
    }
    if run.metrics().exists() {
        anyhow::bail!(
            "{} exists already: pass --resume to continue it, or --name NEW for a new run",
            run.root.display()
        );
    }
    Ok((cfg, run))
}

/// Refuses settings that are test modes only: with `sim.attempts = once` every robot leaves the
/// world after one attempt, and the rest of the run would train on nothing.
fn trains(cfg: &ExperimentConfig, file: &Path) -> anyhow::Result<()> {
    anyhow::ensure!(
        cfg.sim.attempts == sim_host::episode::Attempts::Repeat,
        "{}: sim.attempts = \"once\" is a test mode (`eval --set sim.attempts=once`); training \
         accepts \"repeat\" only (the default)",
        file.display()
    );
    Ok(())
}

/// `host-trainer train`.
pub fn train_command(config: &Path, sets: &[String], resume: bool) -> anyhow::Result<TrainOutcome> {
    let (cfg, run) = resolve_config(config, sets, resume)?;
    let stop = transport::process::stop_flag().map_err(|e| anyhow::anyhow!(e))?;
    let out = train(cfg, run, resume, &move || stop.is_set(), true)?;
    eprintln!(
        "run {}: {:?}; summary {}",
        out.run.root.display(),
        out.stop,
        out.run.summary().display()
    );
    Ok(out)
}

/// Trains one run to its end (budget, stop, sim gone, divergence), then evaluates and reports.
pub fn train(
    cfg: ExperimentConfig,
    run: RunDir,
    resume: bool,
    stop: &dyn Fn() -> bool,
    show_progress: bool,
) -> anyhow::Result<TrainOutcome> {
    write_atomic(&run.config(), cfg.to_toml()?.as_bytes())?;
    let key = run.auth_key_or_create()?;
    let run_id = run_id_or_create(&run)?;
    let map = sim_host::map::load(&cfg.map.path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let outline = MapOutline {
        solids: map
            .solids
            .iter()
            .map(|p| p.iter().map(|v| (v.x, v.y)).collect())
            .collect(),
        min: (map.bounds.0.x, map.bounds.0.y),
        max: (map.bounds.1.x, map.bounds.1.y),
    };

    let bar = progress_bar(&cfg, show_progress);
    let mut on_progress = |t: &Trainer| {
        if let Some(b) = &bar {
            let wall = t.wall_s().max(1e-6);
            b.set_position(t.state.env_step);
            b.set_message(format!(
                "ep.attempts {}  success {:.1}% (recent {:.1}%)  updates {} ({:.0}/s)  policy v{}  \
                 validation {} (best {})",
                t.team.attempts,
                100.0 * t.team.success_rate(),
                100.0 * t.recent_success(),
                t.state.updates,
                t.state.updates as f64 / wall,
                t.state.policy_version,
                crate::eval::pct(t.state.validation_score),
                crate::eval::pct(t.state.best_validation_score)
            ));
        }
    };

    let (stop_reason, trainer) = match cfg.run.process {
        Process::InProcess => {
            let mut trainer = Trainer::new(cfg.clone(), run.clone(), run_id, key, resume, true)?;
            let (mut down_tx, down_rx) = transport::mem_pair();
            let (up_tx, up_rx) = transport::mem_pair();
            let sim_stop = Arc::new(AtomicBool::new(false));
            let running = Arc::new(AtomicBool::new(true));
            let handle = {
                let (cfg, map, sim_stop, running) =
                    (cfg.clone(), map.clone(), sim_stop.clone(), running.clone());
                std::thread::Builder::new()
                    .name("sim".into())
                    .spawn(move || {
                        let (mut up_tx, mut down_rx) = (up_tx, down_rx);
                        let r = sim_loop(
                            &cfg,
                            &map,
                            run_id,
                            key,
                            &mut up_tx,
                            &mut down_rx,
                            SimServe {
                                stop: Arc::new(move || sim_stop.load(Ordering::SeqCst)),
                                own_robots: None,
                                join: false,
                            },
                        );
                        running.store(false, Ordering::SeqCst);
                        r
                    })?
            };
            let r = {
                let mut rx = ThreadRx {
                    rx: up_rx,
                    running: running.clone(),
                };
                let mut link = Link {
                    tx: &mut down_tx,
                    rx: &mut rx,
                };
                trainer.run(&mut link, stop, &mut on_progress)
            };
            sim_stop.store(true, Ordering::SeqCst);
            drop(down_tx);
            match handle.join() {
                Ok(Err(e)) if r.is_ok() => eprintln!("sim thread: {e:#}"),
                Err(_) => eprintln!("sim thread panicked"),
                _ => {}
            }
            (r?, trainer)
        }
        Process::Separate if cfg.run.transport == TransportKind::Zenoh => {
            let mut trainer = Trainer::new(cfg.clone(), run.clone(), run_id, key, resume, true)?;
            let service = transport::run_id::format(run_id);
            let mut zcfg = transport::zenoh::ZenohConfig::new(
                transport::zenoh::Endpoint::Listen(cfg.run.zenoh_listen.clone()),
                "trainer",
            );
            zcfg.tls = cfg.zenoh_tls();
            let (mut tx, rx) =
                transport::zenoh::open_side(&service, transport::iox2::Side::Trainer, &zcfg)
                    .with_context(|| {
                        format!(
                            "run.zenoh_listen = {:?} (TLS files: run.zenoh_tls_ca, _cert, _key)",
                            cfg.run.zenoh_listen
                        )
                    })?;
            let mut rx = HostsRx::new(
                rx,
                &cfg.run.robot_hosts,
                run_id,
                key,
                Duration::from_secs_f64(cfg.run.peer_timeout_s.max(0.0)),
                cfg.run.host_lost,
            );
            eprintln!(
                "listening on {} for robot hosts {:?} (run id {service})",
                cfg.run.zenoh_listen, cfg.run.robot_hosts
            );
            let r = if wait_for_hosts(&mut rx, &tx, stop) {
                rx.start();
                let mut link = Link {
                    tx: &mut tx,
                    rx: &mut rx,
                };
                trainer.run(&mut link, stop, &mut on_progress)
            } else {
                Ok(StopReason::Interrupted)
            };
            if rx.replayed_heartbeats + rx.foreign_heartbeats > 0 {
                eprintln!(
                    "robot hosts: {} replayed and {} foreign sim heartbeats dropped",
                    rx.replayed_heartbeats, rx.foreign_heartbeats
                );
            }
            (r?, trainer)
        }
        Process::Separate => {
            let service = transport::run_id::format(run_id);
            let attach =
                resume && transport::iox2::side_running(&service, transport::iox2::Side::Sim);
            let mut trainer = Trainer::new(cfg.clone(), run.clone(), run_id, key, resume, !attach)?;
            let (mut tx, mut rx) = transport::iox2::open_trainer_side(&service)?;
            let mut child = if attach {
                eprintln!("attaching to the running sim of {}", run.root.display());
                None
            } else {
                Some(spawn_sim(&run)?)
            };
            tx.wait_for_peer(Duration::from_secs(30))
                .context("the sim process did not connect within 30 s")?;
            let r = {
                let mut link = Link {
                    tx: &mut tx,
                    rx: &mut rx,
                };
                trainer.run(&mut link, stop, &mut on_progress)
            };
            if let Some(c) = child.as_mut() {
                let _ = c.terminate();
            }
            (r?, trainer)
        }
    };
    if let Some(b) = &bar {
        b.finish();
    }

    // Report: evaluation, plots, summary.
    let mut eval_json = None;
    let mut eval_runs = Vec::new();
    if cfg.run.eval_at_end && matches!(stop_reason, StopReason::Budget) {
        let opts = EvalOptions {
            map: cfg.map.path.clone(),
            start_set: None,
            runs: cfg.run.eval_runs,
            minutes: cfg.run.eval_minutes,
            seed: None,
            limit_from: sim_host::episode::LimitFrom::Attempt,
            agents: None,
            driver: crate::eval::EvalDriver::Policy,
            attempt_limit: None,
            prior_map: None,
            snapshots: None,
        };
        eprintln!(
            "evaluating: {} runs of {} steps ...",
            opts.runs,
            cfg.eval_steps()
        );
        // The best-validated checkpoint (`run.test_checkpoint = "best"`), else the last policy.
        let best = match cfg.run.test_checkpoint {
            crate::config::CheckpointChoice::Best => run.read_best_checkpoint().transpose()?,
            crate::config::CheckpointChoice::Last => None,
        };
        let loaded = match &best {
            Some((dir, st)) => {
                eprintln!(
                    "testing {} (validation score {} at env step {})",
                    dir.display(),
                    crate::eval::pct(st.best_validation_score),
                    st.best_validation_step
                );
                Some((crate::eval::load_checkpoint(&cfg, dir)?, dir.clone()))
            }
            None => None,
        };
        let tested = match &loaded {
            Some(((learner, calib), dir)) => crate::eval::evaluate(
                learner.as_ref(),
                &cfg,
                &opts,
                calib.as_ref().map(|c| c.samples()),
            )
            .map(|mut r| {
                r.checkpoint = Some(dir.display().to_string());
                r
            }),
            None => crate::eval::evaluate(
                trainer.learner.as_ref(),
                &cfg,
                &opts,
                Some(trainer.calibration()),
            )
            .map(|mut r| {
                r.checkpoint = Some(run.checkpoint().display().to_string());
                r
            }),
        };
        match tested {
            Ok(r) => {
                eval_runs = r.box_plot_runs();
                crate::eval::print_result(&r, false)?;
                let mut v = serde_json::to_value(&r)?;
                if let Some(o) = v.as_object_mut() {
                    o.remove("per_run");
                }
                eval_json = Some(v);
            }
            Err(e) => eprintln!("evaluation failed: {e:#}"),
        }
    }
    trainer.map.export_ros(&run.root, "map")?;
    if cfg.run.plots {
        write_plots(&run, &cfg, &trainer, &outline, &eval_runs)?;
    }
    let summary = trainer.write_summary(Some(&stop_reason), eval_json.as_ref())?;
    if let StopReason::Diverged(m) = &stop_reason {
        anyhow::bail!(
            "{m} (the last good checkpoint is in {})",
            run.checkpoint().display()
        );
    }
    Ok(TrainOutcome {
        run,
        stop: stop_reason,
        summary,
    })
}

fn write_plots(
    run: &RunDir,
    cfg: &ExperimentConfig,
    trainer: &Trainer,
    outline: &MapOutline,
    eval_runs: &[(Vec<f64>, f64)],
) -> anyhow::Result<()> {
    let rows = crate::metrics::read_metrics(&run.metrics())?;
    let title = format!("{} ({})", cfg.run.name, trainer.learner.name());
    let dir = run.plots();
    std::fs::create_dir_all(&dir)?;
    plots::success_ratio(
        &dir.join("success_ratio.png"),
        &rows,
        cfg.robots.count,
        &title,
    )?;
    plots::heatmap(
        &dir.join("heatmap.png"),
        outline,
        &trainer.tracker.footprint,
        &title,
    )?;
    plots::trajectories(
        &dir.join("trajectories.png"),
        outline,
        &trainer.tracker.footprint,
        &title,
    )?;
    if !eval_runs.is_empty() {
        plots::eval_box(&dir.join("eval_box.png"), eval_runs, &title)?;
    }
    Ok(())
}

fn progress_bar(cfg: &ExperimentConfig, show: bool) -> Option<indicatif::ProgressBar> {
    if !show {
        return None;
    }
    let b = if cfg.run.budget_steps > 0 {
        indicatif::ProgressBar::new(cfg.run.budget_steps)
    } else {
        indicatif::ProgressBar::new_spinner()
    };
    let style = indicatif::ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] steps {pos} ({per_sec}) {msg}",
    )
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner());
    b.set_style(style);
    Some(b)
}

/// Starts the robots' process: this executable's hidden `sim-serve --run DIR` subcommand, which
/// reads the run's resolved config, run id and key and runs [`sim_loop`] over iceoryx2.
fn spawn_sim(run: &RunDir) -> anyhow::Result<transport::process::ChildGuard> {
    let exe = std::env::current_exe()?;
    let args = vec![
        "sim-serve".to_string(),
        "--run".into(),
        run.root.display().to_string(),
    ];
    transport::process::spawn_sim(&exe, &args)
        .with_context(|| format!("starting {} sim-serve", exe.display()))
}

/// Where a robot host of a Zenoh run connects and which robots it owns (`sim-serve --connect`).
#[derive(Debug, Clone)]
pub struct RobotHost {
    /// The trainer's endpoint, `tcp/<address>:<port>`.
    pub connect: String,
    /// This host's name, one of the trainer's `run.robot_hosts`.
    pub host: String,
    /// The robots whose frames this host sends (`A..B`, B exclusive); `None`: all of them.
    pub robots: Option<std::ops::Range<u16>>,
    /// Its TLS files, for a `tls/` endpoint (docs/transport.md, "TLS").
    pub tls: Option<transport::zenoh::TlsFiles>,
}

/// Reads `A..B` (robot ids A to B-1) for `--robots`, checked against the run's robot count.
pub fn parse_robots(s: &str, count: usize) -> anyhow::Result<std::ops::Range<u16>> {
    let accepted = format!("expected A..B with 0 <= A < B <= {count} (robots.count), e.g. 0..2");
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| anyhow::anyhow!("--robots {s:?}: {accepted}"))?;
    let (Ok(a), Ok(b)) = (a.trim().parse::<u16>(), b.trim().parse::<u16>()) else {
        anyhow::bail!("--robots {s:?}: {accepted}");
    };
    if a >= b || b as usize > count {
        anyhow::bail!("--robots {s:?}: {accepted}");
    }
    Ok(a..b)
}

/// `host-trainer sim-serve --run DIR`: the sim process of a two-process run (iceoryx2), or with
/// `remote` a robot host of a Zenoh run: it connects to the trainer, simulates the whole world
/// and sends its own robots' frames (docs/sim.md, "Several robot hosts").
pub fn sim_serve_command(run_dir: &Path, remote: Option<RobotHost>) -> anyhow::Result<()> {
    let run = RunDir::open(run_dir);
    let cfg = ExperimentConfig::load(&run.config(), &[])?;
    let key = crate::run_dir::parse_key(std::fs::read_to_string(run.auth_key())?.trim())?;
    let run_id = run_id_or_create(&run)?;
    let map = sim_host::map::load(&cfg.map.path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let stop = transport::process::stop_flag().map_err(|e| anyhow::anyhow!(e))?;
    let service = transport::run_id::format(run_id);
    let stop: sim_host::serve::StopCheck = Arc::new(move || stop.is_set());
    match remote {
        None => {
            let (mut tx, mut rx) = transport::iox2::open_sim_side(&service)?;
            tx.wait_for_peer(Duration::from_secs(30))
                .context("the trainer did not connect within 30 s")?;
            let serve = SimServe {
                stop,
                own_robots: None,
                join: false,
            };
            sim_loop(&cfg, &map, run_id, key, &mut tx, &mut rx, serve)
        }
        Some(h) => {
            transport::zenoh::check_endpoint(&h.connect)
                .map_err(|m| anyhow::anyhow!("--connect: {m}"))?;
            transport::zenoh::check_host(&h.host).map_err(|m| anyhow::anyhow!("--host: {m}"))?;
            let mut zcfg = transport::zenoh::ZenohConfig::new(
                transport::zenoh::Endpoint::Connect(h.connect.clone()),
                &h.host,
            );
            zcfg.tls = h.tls.clone();
            let (mut tx, rx) =
                transport::zenoh::open_side(&service, transport::iox2::Side::Sim, &zcfg)
                    .with_context(|| {
                        format!("--connect {} (--tls-ca, --tls-cert, --tls-key)", h.connect)
                    })?;
            let mut rx = rx.end_when_peer_gone();
            eprintln!(
                "robot host {}: connecting to {} (robots {:?})",
                h.host, h.connect, h.robots
            );
            tx.wait_for_peer(Duration::from_secs(3600))
                .with_context(|| {
                    format!("the trainer at {} did not answer within an hour", h.connect)
                })?;
            let serve = SimServe {
                stop,
                own_robots: h.robots,
                join: true,
            };
            sim_loop(&cfg, &map, run_id, key, &mut tx, &mut rx, serve)
        }
    }
}

/// How [`sim_loop`] serves: when to stop, and which robots' frames it sends.
pub struct SimServe {
    /// A stop request check (Ctrl-C / SIGTERM, or the in-process trainer's end).
    pub stop: sim_host::serve::StopCheck,
    /// Only these robots' frames go up (a robot host of a Zenoh run); `None`: all.
    pub own_robots: Option<std::ops::Range<u16>>,
    /// A robot host of a Zenoh run: start at the trainer's step (`sim_host::serve::Budget::join`),
    /// and say at the end on stderr where it started, where it ended and its robots' policy
    /// versions.
    pub join: bool,
}

/// The robots' side of a run: sim-host's world with agent-core in every robot, served by
/// `sim_host::serve::run` (lockstep: after each step the robots' frames then `Heartbeat{Sim, t}`,
/// and the next step only after the trainer's heartbeat; the trainer frames that came before it are
/// the robots' inbox). Used on a thread (in-process) and in the `sim-serve` child (iceoryx2).
pub fn sim_loop(
    cfg: &ExperimentConfig,
    map: &sim_host::map::Map,
    run_id: u64,
    key: AuthKey,
    up: &mut dyn FrameTx,
    down: &mut dyn FrameRx,
    serve: SimServe,
) -> anyhow::Result<()> {
    let SimServe {
        stop,
        own_robots,
        join,
    } = serve;
    let mut agent = cfg.agent;
    agent.run_id = run_id;
    agent.auth_key = Some(key);
    // Generated worlds: the world active at step 0, its own start set (sim.start_set names one of
    // map.path, the evaluation map); later worlds follow the schedule inside the sim.
    let worlds = cfg.worlds();
    let (generated, sim_cfg) = match &worlds {
        Some(w) => {
            let m = w.map(w.world_at(0)).map_err(|e| anyhow::anyhow!("{e}"))?;
            let mut c = cfg.sim.clone();
            c.start_set = String::new();
            (Some(m), c)
        }
        None => (None, cfg.sim.clone()),
    };
    let map = generated.as_ref().unwrap_or(map);
    let mut sim = sim_host::sim::Sim::new(map, &sim_cfg, &agent, cfg.robots.count, cfg.run.seed)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(w) = worlds {
        sim.set_worlds(w);
    }
    let mode = match cfg.run.mode {
        Mode::Lockstep => sim_host::serve::Mode::Lockstep,
        Mode::FreeRunning => sim_host::serve::Mode::FreeRunning {
            period: Duration::from_secs_f64(cfg.run.free_running_period_s.max(0.0)),
        },
    };
    let budget = sim_host::serve::Budget {
        trainer_timeout: Some(Duration::from_secs(3600)),
        stop: Some(stop),
        own_robots,
        join,
        ..Default::default()
    };
    let r = sim_host::serve::run(&mut sim, up, down, mode, &budget);
    if join {
        let versions: Vec<u32> = sim.agents().iter().map(|a| a.policy_version()).collect();
        eprintln!(
            "robot host: started at step {}, ended at step {}; robots' policy versions {versions:?}",
            sim.started_at(),
            sim.world().time()
        );
    }
    match r {
        Ok(_) => Ok(()),
        // The trainer closed its side: the run is over.
        Err(sim_host::serve::ServeError::Transport(_)) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

/// Waits until every configured robot host is connected (its liveliness token is there; it
/// declared its subscriber before the token, so the first policy reaches it) or a stop request.
/// Says on stderr every 10 s whom it still waits for. Returns false on a stop request.
fn wait_for_hosts(
    rx: &mut HostsRx,
    tx: &transport::zenoh::ZenohTx,
    stop: &dyn Fn() -> bool,
) -> bool {
    let mut said = Instant::now();
    loop {
        // A receive error shows again once the run has started.
        let _ = rx.greet();
        let missing = rx.missing();
        if missing.is_empty() && tx.matched() {
            return true;
        }
        if stop() {
            return false;
        }
        if said.elapsed() >= Duration::from_secs(10) {
            eprintln!("waiting for robot hosts {missing:?}");
            said = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// `host-trainer export-map`.
pub fn export_map_command(run_or_ckpt: &Path, out: Option<&Path>) -> anyhow::Result<()> {
    let (run, dir) = crate::eval::locate_checkpoint(run_or_ckpt)?;
    let cfg = ExperimentConfig::load(&run.config(), &[])?;
    let map = crate::global_map::GlobalMap::load(cfg.map.phase1.clone(), &dir.join("map.bin"))?;
    let out = out.unwrap_or(&run.root);
    map.export_ros(out, "map")?;
    println!("{}", out.join("map.yaml").display());
    Ok(())
}
