//! Several robot hosts, one trainer: the trainer's view of a run spread over hosts (Zenoh).
//!
//! Every robot host simulates the same world deterministically and sends only its own robots'
//! frames (`sim_host::serve::Budget::own_robots`, docs/sim.md), each with its own sim heartbeat
//! per step. The trainer's loop knows one sim; [`HostsRx`] makes the hosts look like one:
//! transitions and requests pass through unchanged, and each host's authenticated
//! `Heartbeat{Sim, t}` is taken (per-host replay check) and held until **every** host still in
//! the run has reported step t. Then one heartbeat of step t goes to the trainer, encoded here
//! under the run key with this receiver's own increasing sequence number (the hosts' numbers
//! start at their own clocks, so one stream of them would not increase). As each host sends its
//! step's frames before its heartbeat, the trainer has the whole group of step t when it sees
//! it; it then answers `Heartbeat{Trainer, t}`, which releases every host for step t+1: lockstep
//! across hosts, with the same groups, in the same order, as one host would give.
//!
//! A host that goes silent: its liveliness token gone (its process or connection ended), or
//! nothing from it for `run.peer_timeout_s` while another host has already reported a newer
//! step. `run.host_lost` chooses: `wait` keeps waiting for it (the run stands still, a line on
//! stderr says for whom), `continue` drops it from the run, and the others go on (its robots'
//! transitions are then missing: `incomplete_groups` counts those steps). When every host is
//! dropped, the sim counts as gone (`sim_alive` false).

use crate::config::HostLost;
use crate::trainer::SimRx;
use shared::envelope::claimed_kind;
use shared::replay::LastSeq;
use shared::{AuthKey, Heartbeat, Kind, Message, Role, MAX_FRAME};
use std::time::{Duration, Instant};
use transport::zenoh::{host_of, ZenohRx};
use transport::{FrameRx, PeerState, RxCounts, TransportError};

/// What the trainer knows of one robot host.
#[derive(Debug)]
struct Host {
    name: String,
    /// Still part of the run (false once dropped under `host_lost = continue`).
    active: bool,
    /// Last step it reported, if any.
    step: Option<u64>,
    last_seq: LastSeq,
    /// When its last heartbeat came.
    heard: Instant,
    /// Frames its robots rejected, as its last heartbeat said.
    rejected: u64,
    /// A wait for it was reported on stderr (once per silence).
    reported: bool,
}

/// The robot hosts of a run behind one [`SimRx`] (see the module doc).
pub struct HostsRx {
    rx: ZenohRx,
    hosts: Vec<Host>,
    run_id: u64,
    key: AuthKey,
    seq: u64,
    /// The last step released to the trainer.
    released: Option<u64>,
    timeout: Duration,
    on_lost: HostLost,
    /// Genuine sim heartbeats on keys of no configured host (counted, not passed on).
    pub foreign_heartbeats: u64,
    /// Sim heartbeats whose sequence number was not newer than their host's last (replays:
    /// counted here, not passed on, as the trainer could not tell them from this receiver's own).
    pub replayed_heartbeats: u64,
}

impl HostsRx {
    /// `hosts`: the configured robot host names (`run.robot_hosts`).
    pub fn new(
        rx: ZenohRx,
        hosts: &[String],
        run_id: u64,
        key: AuthKey,
        timeout: Duration,
        on_lost: HostLost,
    ) -> HostsRx {
        let now = Instant::now();
        HostsRx {
            rx,
            hosts: hosts
                .iter()
                .map(|h| Host {
                    name: h.clone(),
                    active: true,
                    step: None,
                    last_seq: LastSeq::NEW,
                    heard: now,
                    rejected: 0,
                    reported: false,
                })
                .collect(),
            run_id,
            key,
            seq: transport::host_seq_start(),
            released: None,
            timeout,
            on_lost,
            foreign_heartbeats: 0,
            replayed_heartbeats: 0,
        }
    }

    /// Starts the silence clocks: call once every host is connected (the wait for the hosts is
    /// no silence).
    pub fn start(&mut self) {
        let now = Instant::now();
        for h in &mut self.hosts {
            h.heard = now;
        }
    }

    /// The configured hosts whose liveliness token is not there (yet, or any more).
    pub fn missing(&self) -> Vec<String> {
        let alive = self.rx.hosts_alive();
        self.hosts
            .iter()
            .filter(|h| !alive.contains(&h.name))
            .map(|h| h.name.clone())
            .collect()
    }

    /// Hosts still in the run.
    pub fn active(&self) -> Vec<String> {
        self.hosts
            .iter()
            .filter(|h| h.active)
            .map(|h| h.name.clone())
            .collect()
    }

    /// Takes one heartbeat of `host`; returns the step to release, if this completed one.
    fn on_beat(&mut self, host: &str, seq: u64, b: &Heartbeat) -> Result<Option<u64>, ()> {
        let Some(h) = self.hosts.iter_mut().find(|h| h.name == host) else {
            self.foreign_heartbeats += 1;
            return Ok(None);
        };
        if !h.last_seq.accept(seq) {
            return Err(());
        }
        h.step = Some(h.step.map_or(b.step, |s| s.max(b.step)));
        h.heard = Instant::now();
        h.rejected = b.rejected;
        h.reported = false;
        Ok(self.complete())
    }

    /// The newest step every active host has reported, if newer than the last released.
    fn complete(&self) -> Option<u64> {
        let mut min: Option<u64> = None;
        for h in self.hosts.iter().filter(|h| h.active) {
            let s = h.step?;
            min = Some(min.map_or(s, |m| m.min(s)));
        }
        let m = min?;
        match self.released {
            Some(r) if m <= r => None,
            _ => Some(m),
        }
    }

    /// The heartbeat of `step` for the trainer, under the run key.
    fn release(&mut self, step: u64, f: &mut dyn FnMut(&[u8])) {
        self.released = Some(step);
        self.seq = self.seq.saturating_add(1);
        let rejected = self
            .hosts
            .iter()
            .fold(0u64, |a, h| a.saturating_add(h.rejected));
        let hb = Message::Heartbeat(Heartbeat {
            role: Role::Sim,
            step,
            time_ms: 0,
            rejected,
        });
        let mut buf = [0u8; MAX_FRAME];
        // Our own frame of a fixed kind: encoding cannot fail short of a bug; then the trainer
        // simply sees no heartbeat and the silence handling applies.
        if let Ok(n) = shared::encode(&hb, self.run_id, self.seq, &self.key, &mut buf) {
            f(&buf[..n]);
        }
    }

    /// Notices hosts gone or silent and applies `run.host_lost`; may release a step.
    fn check_silence(&mut self, f: &mut dyn FnMut(&[u8])) {
        let newest = self.hosts.iter().filter_map(|h| h.step).max();
        let mut dropped = false;
        for i in 0..self.hosts.len() {
            let h = &self.hosts[i];
            if !h.active {
                continue;
            }
            let gone = self.rx.host_state(&h.name) == PeerState::Gone;
            let behind = match (h.step, newest) {
                (Some(s), Some(n)) => s < n,
                (None, Some(_)) => true,
                _ => false,
            };
            let silent = behind && h.heard.elapsed() > self.timeout;
            if !(gone || silent) {
                continue;
            }
            let why = if gone {
                "its connection is gone".to_string()
            } else {
                format!("silent for more than {:.1} s", self.timeout.as_secs_f64())
            };
            match self.on_lost {
                HostLost::Wait => {
                    if !self.hosts[i].reported {
                        eprintln!(
                            "robot host {}: {why}; waiting for it (run.host_lost = \"wait\")",
                            self.hosts[i].name
                        );
                        self.hosts[i].reported = true;
                    }
                }
                HostLost::Continue => {
                    eprintln!(
                        "robot host {}: {why}; going on without it (run.host_lost = \"continue\")",
                        self.hosts[i].name
                    );
                    self.hosts[i].active = false;
                    dropped = true;
                }
            }
        }
        if dropped {
            if let Some(s) = self.complete() {
                self.release(s, f);
            }
        }
    }
}

impl FrameRx for HostsRx {
    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, TransportError> {
        let mut n = 0;
        let mut beats: Vec<(String, u64, Heartbeat)> = Vec::new();
        let (run_id, key) = (self.run_id, &self.key);
        let res = self.rx.drain_keyed(&mut |k, frame| {
            if claimed_kind(frame) == Some(Kind::Heartbeat) {
                if let (Some(host), Ok((h, Message::Heartbeat(b)))) =
                    (host_of(k), shared::decode(frame, run_id, key))
                {
                    if b.role == Role::Sim {
                        beats.push((host.to_string(), h.seq, b));
                        return;
                    }
                }
            }
            // Everything else (and heartbeats that do not decode: the trainer counts them).
            f(frame);
            n += 1;
        });
        // Heartbeats after the drain: in lockstep every host sent its step's frames before its
        // heartbeat, and none sends the next step's before the trainer's answer, so the frames
        // just passed on belong to the step released here (or an earlier one).
        for (host, seq, b) in beats {
            match self.on_beat(&host, seq, &b) {
                Ok(Some(step)) => {
                    self.release(step, f);
                    n += 1;
                }
                Ok(None) => {}
                Err(()) => self.replayed_heartbeats += 1,
            }
        }
        self.check_silence(f);
        res?;
        Ok(n)
    }

    fn counts(&self) -> RxCounts {
        self.rx.counts()
    }
}

impl SimRx for HostsRx {
    fn sim_alive(&self) -> bool {
        self.hosts.iter().any(|h| h.active)
    }
}
