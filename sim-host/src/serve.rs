//! `serve`: the sim as the robots' side of a run, talking to the trainer over a
//! frame transport (iceoryx2 between processes, or `transport::mem_pair` in tests).
//!
//! Lockstep (docs/architecture.md): after each step the sim sends every frame
//! the robots sent up, then `Heartbeat { role: Sim, step }`, and waits for the
//! trainer's `Heartbeat { role: Trainer, step }`. Frames that arrived before that
//! heartbeat (policy chunks, map tiles) are delivered to every robot's inbox in
//! the next step. Training is then reproducible bit for bit.
//!
//! Free-running: the sim steps at a fixed pace (or as fast as it can) without
//! waiting; whatever the trainer sent since the last step is delivered in the
//! next one (the paper's asynchronous cloud).
//!
//! Every frame is authenticated under the run key (`docs/wire.md`). The sim
//! takes a trainer heartbeat only if its tag is good and its sequence number is
//! newer than the last one taken (a recorded heartbeat sent again is dropped and
//! counted); every other down frame goes to the robots, which check it
//! themselves. The sim's heartbeat carries the frames rejected so far (the
//! robots' and its own), which the trainer reports.

use crate::sim::{Sim, StepOutput};
use shared::replay::LastSeq;
use shared::{AuthKey, Heartbeat, Kind, Message, Role, MAX_FRAME};
use std::sync::Arc;
use std::time::{Duration, Instant};
use transport::{FrameRx, FrameTx, TransportError};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Wait for the trainer's heartbeat after every step.
    Lockstep,
    /// Step every `period` (zero: as fast as possible) without waiting.
    FreeRunning { period: Duration },
}

/// A stop request check (e.g. `transport::process::stop_flag()`'s `is_set`).
pub type StopCheck = Arc<dyn Fn() -> bool + Send + Sync>;

/// When to stop.
#[derive(Clone, Default)]
pub struct Budget {
    /// Stop after this many steps.
    pub steps: Option<u64>,
    /// Stop after this much wall time.
    pub wall: Option<Duration>,
    /// Lockstep: give up when the trainer's heartbeat takes longer than this (default 60 s).
    pub trainer_timeout: Option<Duration>,
    /// Stop when this returns true (Ctrl-C / SIGTERM).
    pub stop: Option<StopCheck>,
    /// Only these robots' frames go up (`None`: every robot's). A robot host of a run spread over
    /// several hosts simulates the whole world, every robot with its agent, so that every host's
    /// world stays the same step for step (the robots meet, and every host gets the same trainer
    /// frames), but sends only the transitions and requests of the robots it owns: each robot's
    /// frames reach the trainer exactly once (docs/sim.md, "Several robot hosts").
    pub own_robots: Option<std::ops::Range<u16>>,
    /// Lockstep: before the first step, ask to join (`Heartbeat{Sim, shared::JOIN_STEP}` under the
    /// run key, repeated until answered), wait for the trainer's heartbeat and start the world's
    /// clock at its step ([`Sim::start_at`]): 0 at a run's start, the trainer's current step when
    /// a robot host (re)joins a running run. The robots then number their frames from the
    /// host's start time ([`Sim::count_from`]), so a restarted host's are not taken for replays. The trainer frames that came before that heartbeat
    /// (its policy and map tiles) reach the robots in the second step, as a fresh sim's first
    /// policy does. Ignored when free-running.
    pub join: bool,
}

impl std::fmt::Debug for Budget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Budget")
            .field("steps", &self.steps)
            .field("wall", &self.wall)
            .field("trainer_timeout", &self.trainer_timeout)
            .field("stop", &self.stop.is_some())
            .field("own_robots", &self.own_robots)
            .field("join", &self.join)
            .finish()
    }
}

#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ServeStats {
    pub steps: u64,
    pub frames_up: u64,
    pub frames_down: u64,
    pub trainer_heartbeats: u64,
    pub goals: u64,
    pub collisions: u64,
    pub timeouts: u64,
    /// Frames of heartbeat kind the sim rejected (bad tag, wrong run, replayed, malformed).
    pub rejected_heartbeats: u64,
    /// With `Budget::join`: the trainer's step the world started at.
    pub joined_at: Option<u64>,
    /// With `Budget::join`: join requests sent before the trainer's heartbeat came.
    pub join_requests: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("transport: {0}")]
    Transport(#[from] TransportError),
    #[error("no trainer heartbeat for step {step} within {timeout:?}")]
    TrainerTimeout { step: u64, timeout: Duration },
    #[error("no trainer heartbeat to join the run at within {timeout:?} (a robot host starts at the trainer's step)")]
    JoinTimeout { timeout: Duration },
    #[error("cannot encode the sim heartbeat: {0:?}")]
    Encode(shared::WireError),
    #[error("the robots have no run key (pass --auth-key-file): every frame is authenticated")]
    NoKey,
}

/// What a down frame is to the sim.
enum Down {
    /// A genuine, fresh trainer (or sim) heartbeat.
    Beat(Heartbeat),
    /// Heartbeat kind byte but forged, of another run, replayed or malformed.
    Rejected,
    /// Anything else: for the robots.
    Other,
}

/// Sorts one down frame; `last` is the sequence number of the last heartbeat taken.
fn classify(f: &[u8], run_id: u64, key: &AuthKey, last: &mut LastSeq) -> Down {
    if shared::envelope::claimed_kind(f) != Some(Kind::Heartbeat) {
        return Down::Other;
    }
    match shared::decode(f, run_id, key) {
        Ok((h, Message::Heartbeat(b))) if last.accept(h.seq) => Down::Beat(b),
        _ => Down::Rejected,
    }
}

/// The robot an up frame speaks for (transitions and update requests), `None` for anything else.
/// The sim's own frames, so they decode; the check costs one MAC per frame.
fn robot_of(f: &[u8], run_id: u64, key: &AuthKey) -> Option<u16> {
    match shared::decode(f, run_id, key) {
        Ok((_, Message::Transition(t))) => Some(t.robot),
        Ok((_, Message::UpdateRequest(r))) => Some(r.robot),
        _ => None,
    }
}

fn now_ms(t0: Instant) -> u64 {
    t0.elapsed().as_millis() as u64
}

/// How often a joining robot host repeats its join request (one may go out before the
/// trainer's subscriber has matched ours, and is then lost).
const JOIN_REQUEST_EVERY: Duration = Duration::from_millis(500);

/// `Budget::join`: asks to join (`Heartbeat{Sim, JOIN_STEP}`, every [`JOIN_REQUEST_EVERY`]) and
/// drains until the trainer's heartbeat; the frames before it go to `early`. Returns its step, or
/// `None` on a stop request.
#[allow(clippy::too_many_arguments)]
fn join(
    tx: &mut dyn FrameTx,
    rx: &mut dyn FrameRx,
    run_id: u64,
    key: &AuthKey,
    seq: &mut u64,
    last_beat: &mut LastSeq,
    early: &mut Vec<Vec<u8>>,
    stats: &mut ServeStats,
    timeout: Duration,
    budget: &Budget,
) -> Result<Option<u64>, ServeError> {
    let started = Instant::now();
    let mut asked: Option<Instant> = None;
    let mut buf = [0u8; MAX_FRAME];
    let mut at: Option<u64> = None;
    while at.is_none() {
        if asked.is_none_or(|t| t.elapsed() >= JOIN_REQUEST_EVERY) {
            *seq = seq.saturating_add(1);
            let hello = Message::Heartbeat(Heartbeat {
                role: Role::Sim,
                step: shared::JOIN_STEP,
                time_ms: now_ms(started),
                rejected: stats.rejected_heartbeats,
            });
            let n =
                shared::encode(&hello, run_id, *seq, key, &mut buf).map_err(ServeError::Encode)?;
            // A send that fails is the next request's to make up for.
            let _ = tx.send(&buf[..n]);
            stats.join_requests += 1;
            asked = Some(Instant::now());
        }
        rx.drain(&mut |f| {
            if at.is_some() {
                early.push(f.to_vec());
                return;
            }
            match classify(f, run_id, key, last_beat) {
                Down::Beat(h) if h.role == Role::Trainer => {
                    stats.trainer_heartbeats += 1;
                    at = Some(h.step);
                }
                Down::Beat(_) => {}
                Down::Rejected => stats.rejected_heartbeats += 1,
                Down::Other => {
                    early.push(f.to_vec());
                    stats.frames_down += 1;
                }
            }
        })?;
        if at.is_some() {
            break;
        }
        if started.elapsed() > timeout {
            return Err(ServeError::JoinTimeout { timeout });
        }
        if budget.stop.as_ref().is_some_and(|s| s()) {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    Ok(at)
}

/// Runs `sim` against a trainer until the budget is spent. Returns what happened.
pub fn run(
    sim: &mut Sim,
    tx: &mut dyn FrameTx,
    rx: &mut dyn FrameRx,
    mode: Mode,
    budget: &Budget,
) -> Result<ServeStats, ServeError> {
    let t0 = Instant::now();
    let run_id = sim.run_id();
    let key = sim.auth_key().ok_or(ServeError::NoKey)?;
    let mut last_beat = LastSeq::NEW;
    let timeout = budget.trainer_timeout.unwrap_or(Duration::from_secs(60));
    let mut stats = ServeStats::default();
    let mut out = StepOutput::default();
    // Trainer frames for the next step, and (lockstep) any that came after its heartbeat.
    let mut pending: Vec<Vec<u8>> = Vec::new();
    let mut early: Vec<Vec<u8>> = Vec::new();
    let mut buf = [0u8; MAX_FRAME];
    let mut seq = transport::host_seq_start();
    let mut next_tick = Instant::now();
    if budget.join && mode == Mode::Lockstep {
        let step = join(
            tx,
            rx,
            run_id,
            &key,
            &mut seq,
            &mut last_beat,
            &mut early,
            &mut stats,
            timeout,
            budget,
        )?;
        let Some(step) = step else {
            return Ok(stats);
        };
        sim.start_at(step);
        sim.count_from(transport::host_seq_start());
        stats.joined_at = Some(step);
    }
    loop {
        if budget.steps.is_some_and(|n| stats.steps >= n)
            || budget.wall.is_some_and(|w| t0.elapsed() >= w)
            || budget.stop.as_ref().is_some_and(|s| s())
        {
            return Ok(stats);
        }
        sim.step_into(&pending, &mut out);
        pending.clear();
        pending.append(&mut early);
        stats.steps += 1;
        for e in &out.events {
            match e.kind {
                crate::EventKind::Goal => stats.goals += 1,
                crate::EventKind::Collision => stats.collisions += 1,
                crate::EventKind::Timeout => stats.timeouts += 1,
            }
        }
        seq = seq.saturating_add(1);
        let hb = Message::Heartbeat(Heartbeat {
            role: Role::Sim,
            step: out.step,
            time_ms: now_ms(t0),
            rejected: sim.rejected().saturating_add(stats.rejected_heartbeats),
        });
        let n = shared::encode(&hb, run_id, seq, &key, &mut buf).map_err(ServeError::Encode)?;
        // The step's frames, then its heartbeat, in one batch: over iceoryx2 one
        // shared-memory sample per step instead of one per robot (the receiver
        // still drains them one by one, in this order).
        let mut batch: Vec<&[u8]> = Vec::with_capacity(out.to_cloud.len() + 1);
        match &budget.own_robots {
            None => batch.extend(out.to_cloud.iter()),
            Some(own) => batch.extend(
                out.to_cloud
                    .iter()
                    .filter(|f| robot_of(f, run_id, &key).is_none_or(|r| own.contains(&r))),
            ),
        }
        stats.frames_up += batch.len() as u64;
        batch.push(&buf[..n]);
        tx.send_batch(&batch)?;

        match mode {
            Mode::Lockstep => {
                let step = out.step;
                let started = Instant::now();
                let mut spins = 0u32;
                let mut got = false;
                while !got {
                    rx.drain(&mut |f| {
                        if got {
                            early.push(f.to_vec());
                            return;
                        }
                        match classify(f, run_id, &key, &mut last_beat) {
                            Down::Beat(h) if h.role == Role::Trainer => {
                                stats.trainer_heartbeats += 1;
                                got |= h.step >= step;
                            }
                            Down::Beat(_) => {}
                            Down::Rejected => stats.rejected_heartbeats += 1,
                            Down::Other => {
                                pending.push(f.to_vec());
                                stats.frames_down += 1;
                            }
                        }
                    })?;
                    if got {
                        break;
                    }
                    if started.elapsed() > timeout {
                        return Err(ServeError::TrainerTimeout { step, timeout });
                    }
                    if budget.stop.as_ref().is_some_and(|s| s()) {
                        return Ok(stats);
                    }
                    spins += 1;
                    if spins < 200 {
                        std::thread::yield_now();
                    } else {
                        std::thread::sleep(Duration::from_micros(50));
                    }
                }
                stats.frames_down += early.len() as u64;
            }
            Mode::FreeRunning { period } => {
                rx.drain(&mut |f| match classify(f, run_id, &key, &mut last_beat) {
                    Down::Beat(_) => stats.trainer_heartbeats += 1,
                    Down::Rejected => stats.rejected_heartbeats += 1,
                    Down::Other => {
                        pending.push(f.to_vec());
                        stats.frames_down += 1;
                    }
                })?;
                if !period.is_zero() {
                    next_tick += period;
                    let now = Instant::now();
                    if next_tick > now {
                        std::thread::sleep(next_tick - now);
                    } else {
                        next_tick = now; // running late: do not try to catch up
                    }
                }
            }
        }
    }
}
