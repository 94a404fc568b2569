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
//!
//! Joining: a robot host asks to join (`Heartbeat{Sim, shared::JOIN_STEP}` under the run key,
//! repeated every 0.5 s), waits for the trainer's heartbeat before its first step and starts its
//! world's clock at that heartbeat's step (`sim_host::serve::Budget::join`). The run starts
//! ([`HostsRx::start`], step 0) when every configured host has a liveliness token **and** has asked
//! under the run key: a token proves nothing, any Zenoh session can declare one under any name. A
//! host that asks again after it has reported steps (a restarted process, a reconnect) rejoins:
//! it is part of the run again (also after `continue` dropped it), and [`SimRx::take_join`] asks
//! the trainer to send the current policy and map tiles, then its heartbeat of the last released
//! step, at which the host's world starts anew (its robots at their starts, first episode). The
//! request's sequence number must be newer than the host's last (a replayed one is counted and
//! ignored); a host still joining that asks again is answered again at most every 2 s. Every
//! host gets those frames (one publisher); the others ignore the heartbeat, as it is not newer than
//! the step they wait for. From then on the hosts' world copies differ (the rejoined one restarted,
//! the others did not), so a run with a rejoin is no longer the run of one host: docs/transport.md,
//! "Hosts that stop, die and rejoin".
//!
//! What happened is counted in [`HostEvents`] (summary.json `counters.hosts`, progress.csv).

use crate::config::HostLost;
use crate::trainer::{Join, SimRx};
use serde::Serialize;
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
    /// Counted as silent in this silence ([`HostEvents::silent`]).
    silent: bool,
    /// Counted as gone for its current Zenoh session ([`HostEvents::gone`]).
    gone: bool,
    /// A genuine join request of it has come (the run starts when every host has sent one).
    asked: bool,
    /// Let in (at the start or rejoined) and not yet reporting steps: its join requests are
    /// repeats, not a new session.
    joining: bool,
    /// When its last join request was answered.
    answered: Option<Instant>,
}

/// A joining host's repeated request is answered again (policy, map, heartbeat) at most this
/// often: the first answer may have been lost, but a burst of requests is one join.
const JOIN_ANSWER_EVERY: Duration = Duration::from_secs(2);

/// Frames (other than join requests) kept from before the run's start for the trainer to judge.
const HELD_BEFORE_START: usize = 256;

/// What happened to the robot hosts of a run (summary.json `counters.hosts`; the first three are
/// also progress.csv's `host_silent`, `host_gone`, `host_rejoined`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct HostEvents {
    /// Silences: a host behind another's step and without a heartbeat for more than
    /// `run.peer_timeout_s` (once per silence; it ends with its next heartbeat).
    pub silent: u64,
    /// Connections gone: a host's liveliness token removed (its process or its session ended;
    /// once per session).
    pub gone: u64,
    /// Hosts dropped from the run under `run.host_lost = "continue"`.
    pub dropped: u64,
    /// Hosts back with a new session (restarted, reconnected), given the policy, the map and the
    /// step to start at.
    pub rejoined: u64,
    /// The longest time between two heartbeats of one host, milliseconds (a stopped host's
    /// stop shows here; in lockstep a host also waits for the slowest one).
    pub longest_gap_ms: u64,
    /// Frames that came before the run's start beyond the first 256 (those are kept and judged
    /// by the trainer): dropped unread. Robot hosts send nothing but join requests then.
    pub early_dropped: u64,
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
    /// Silences, losses, drops and rejoins.
    pub events: HostEvents,
    /// A join the trainer has not answered yet ([`SimRx::take_join`]).
    join: Option<Join>,
    /// [`HostsRx::start`] was called.
    started: bool,
    /// Frames from before the start, handed to the trainer at its first drain.
    held: Vec<Vec<u8>>,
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
                    silent: false,
                    gone: false,
                    asked: false,
                    joining: false,
                    answered: None,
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
            events: HostEvents::default(),
            join: None,
            started: false,
            held: Vec::new(),
        }
    }

    /// Starts the silence clocks and the run: call once no host is [`missing`](Self::missing)
    /// (the wait for the hosts is no silence). The hosts wait for the trainer's heartbeat of step
    /// 0 ([`SimRx::take_join`]); a join request of a host after it has reported a step is a
    /// rejoin.
    pub fn start(&mut self) {
        let now = Instant::now();
        self.started = true;
        for h in &mut self.hosts {
            h.heard = now;
            h.joining = true;
            h.answered = Some(now);
        }
        self.join = Some(Join {
            step: self.released.unwrap_or(0),
            refresh: false,
        });
    }

    /// Before [`HostsRx::start`]: takes the hosts' join requests. Other frames are kept (up to
    /// 256) and handed to the trainer at its first drain, which judges and counts them.
    pub fn greet(&mut self) -> Result<usize, TransportError> {
        let mut held = std::mem::take(&mut self.held);
        let mut early_dropped = 0u64;
        let r = self.drain(&mut |fr| {
            if held.len() < HELD_BEFORE_START {
                held.push(fr.to_vec());
            } else {
                early_dropped += 1;
            }
        });
        self.held = held;
        self.events.early_dropped = self.events.early_dropped.saturating_add(early_dropped);
        r
    }

    /// The configured hosts not there yet: no liveliness token, or no join request under the
    /// run key (a token alone proves nothing: any Zenoh session can declare one).
    pub fn missing(&self) -> Vec<String> {
        let alive = self.rx.hosts_alive();
        self.hosts
            .iter()
            .filter(|h| !h.asked || !alive.contains(&h.name))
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
        let Some(i) = self.hosts.iter().position(|h| h.name == host) else {
            self.foreign_heartbeats += 1;
            return Ok(None);
        };
        if !self.hosts[i].last_seq.accept(seq) {
            return Err(());
        }
        if b.step == shared::JOIN_STEP {
            self.on_join_request(i);
            return Ok(None);
        }
        let h = &mut self.hosts[i];
        h.joining = false;
        h.step = Some(h.step.map_or(b.step, |s| s.max(b.step)));
        let gap = u64::try_from(h.heard.elapsed().as_millis()).unwrap_or(u64::MAX);
        self.events.longest_gap_ms = self.events.longest_gap_ms.max(gap);
        h.heard = Instant::now();
        h.rejected = b.rejected;
        h.reported = false;
        h.silent = false;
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

    /// A genuine join request of host `i`. Before the start it marks the host as there. From a
    /// host that has reported steps since it was let in, it is a rejoin (a restarted or
    /// reconnected host): the host rejoins the run at the last released step. From a host still
    /// joining it is a repeat, answered again at most every [`JOIN_ANSWER_EVERY`].
    fn on_join_request(&mut self, i: usize) {
        let step = self.released.unwrap_or(0);
        let h = &mut self.hosts[i];
        h.asked = true;
        if !self.started {
            return;
        }
        if h.joining {
            if h.answered.is_some_and(|t| t.elapsed() < JOIN_ANSWER_EVERY) {
                return;
            }
        } else {
            eprintln!(
                "robot host {}: asks to join again (restarted or reconnected); it rejoins at \
                 step {step} with the current policy and map",
                h.name
            );
            h.active = true;
            h.joining = true;
            // Its world starts at `step`: only its reports after it count, and it is behind
            // (silence clock from now) while another host has reported a newer one.
            h.step = Some(step);
            h.heard = Instant::now();
            h.reported = false;
            h.silent = false;
            h.gone = false;
            self.events.rejoined = self.events.rejoined.saturating_add(1);
        }
        h.answered = Some(Instant::now());
        self.join = Some(Join {
            step,
            refresh: true,
        });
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
            let h = &mut self.hosts[i];
            if gone && !h.gone {
                h.gone = true;
                self.events.gone = self.events.gone.saturating_add(1);
            }
            if silent && !gone && !h.silent {
                h.silent = true;
                self.events.silent = self.events.silent.saturating_add(1);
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
                    self.events.dropped = self.events.dropped.saturating_add(1);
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
        if self.started {
            for fr in std::mem::take(&mut self.held) {
                f(&fr);
                n += 1;
            }
        }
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
        if self.started {
            self.check_silence(f);
        }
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
    fn dropped_heartbeats(&self) -> u64 {
        self.replayed_heartbeats
            .saturating_add(self.foreign_heartbeats)
    }
    fn host_events(&self) -> HostEvents {
        self.events
    }
    fn take_join(&mut self) -> Option<Join> {
        self.join.take()
    }
    fn join_pending(&self) -> bool {
        self.join.is_some()
    }
    /// Zenoh delivers on its own threads: waiting on its channel wakes at the first sample.
    fn wait(&mut self, timeout: Duration) {
        self.rx.wait(timeout);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use transport::iox2::Side;
    use transport::zenoh::{open_side, Endpoint, ZenohConfig, ZenohTx};
    use transport::FrameTx;

    const RUN: u64 = 0x5EED_0000_0000_0042;

    fn key() -> AuthKey {
        AuthKey::new([9; 32])
    }

    struct Net {
        hosts: HostsRx,
        sims: Vec<(ZenohTx, ZenohRx)>,
        seq: u64,
        id: String,
        ep: String,
    }

    /// A trainer-side `HostsRx` on a free loopback port with robot hosts `names` connected.
    fn net(tag: &str, names: &[&str], on_lost: HostLost, timeout: Duration) -> Net {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let ep = format!("tcp/127.0.0.1:{port}");
        let id = format!("h{}-{tag}", std::process::id());
        let (_tx, rx) = open_side(
            &id,
            Side::Trainer,
            &ZenohConfig::new(Endpoint::Listen(ep.clone()), "trainer"),
        )
        .unwrap();
        let all: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        let hosts = HostsRx::new(rx, &all, RUN, key(), timeout, on_lost);
        let sims: Vec<_> = names
            .iter()
            .map(|n| {
                let s = open_side(
                    &id,
                    Side::Sim,
                    &ZenohConfig::new(Endpoint::Connect(ep.clone()), n),
                )
                .unwrap();
                s.0.wait_for_peer(Duration::from_secs(20)).unwrap();
                s
            })
            .collect();
        let mut n = Net {
            hosts,
            sims,
            seq: 1,
            id,
            ep,
        };
        // Connected, with their liveliness tokens, but no host has asked to join yet.
        let t = Instant::now();
        while n.hosts.rx.hosts_alive().len() < names.len() && t.elapsed() < Duration::from_secs(20)
        {
            std::thread::sleep(Duration::from_millis(5));
        }
        n.hosts.greet().unwrap();
        assert_eq!(
            n.hosts.missing().len(),
            names.len(),
            "a token is not a join"
        );
        for i in 0..names.len() {
            n.ask(i);
        }
        let t = Instant::now();
        while !n.hosts.missing().is_empty() && t.elapsed() < Duration::from_secs(20) {
            n.hosts.greet().unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(n.hosts.missing().is_empty());
        n.hosts.start();
        n
    }

    impl Net {
        /// Host `i` asks to join (a genuine join request, a new sequence number).
        fn ask(&mut self, i: usize) {
            self.seq += 1;
            self.send_only_beat(i, shared::JOIN_STEP, self.seq, &key());
        }
        fn send_only_beat(&mut self, i: usize, step: u64, seq: u64, k: &AuthKey) {
            let hb = Message::Heartbeat(Heartbeat {
                role: Role::Sim,
                step,
                time_ms: 0,
                rejected: 0,
            });
            let mut buf = [0u8; MAX_FRAME];
            let n = shared::encode(&hb, RUN, seq, k, &mut buf).unwrap();
            self.sims[i].0.send(&buf[..n]).unwrap();
        }
        /// Host `i` sends a frame `[i, step]` (standing for its robots' frames), then its heartbeat.
        fn step(&mut self, i: usize, step: u64) {
            self.seq += 1;
            self.send_beat(i, step, self.seq);
        }
        fn send_beat(&mut self, i: usize, step: u64, seq: u64) {
            let hb = Message::Heartbeat(Heartbeat {
                role: Role::Sim,
                step,
                time_ms: 0,
                rejected: i as u64,
            });
            let mut buf = [0u8; MAX_FRAME];
            let n = shared::encode(&hb, RUN, seq, &key(), &mut buf).unwrap();
            let other = [i as u8, step as u8];
            self.sims[i].0.send_batch(&[&other, &buf[..n]]).unwrap();
        }
        /// Drains for a while; returns the other frames and the steps of the heartbeats released.
        fn drain(&mut self) -> (Vec<Vec<u8>>, Vec<u64>) {
            let (mut other, mut beats) = (Vec::new(), Vec::new());
            let t = Instant::now();
            while t.elapsed() < Duration::from_millis(300) {
                self.hosts
                    .drain(&mut |f| match shared::decode(f, RUN, &key()) {
                        Ok((_, Message::Heartbeat(b))) => beats.push(b.step),
                        _ => other.push(f.to_vec()),
                    })
                    .unwrap();
                std::thread::sleep(Duration::from_millis(2));
            }
            (other, beats)
        }
    }

    #[test]
    fn a_step_is_released_once_every_host_reported_it() {
        let mut n = net(
            "lockstep",
            &["a", "b"],
            HostLost::Wait,
            Duration::from_secs(60),
        );
        n.step(0, 1);
        let (other, beats) = n.drain();
        assert_eq!(other, vec![vec![0, 1]], "frames pass through at once");
        assert!(beats.is_empty(), "b has not reported step 1");
        n.step(1, 1);
        let (other, beats) = n.drain();
        assert_eq!(other, vec![vec![1, 1]]);
        assert_eq!(beats, vec![1]);
        // A replayed heartbeat of a (its sequence number again) is counted and releases nothing.
        let seq = n.seq;
        n.send_beat(0, 2, seq - 1);
        n.step(1, 2);
        let (_, beats) = n.drain();
        assert!(beats.is_empty(), "a's step 2 came only as a replay");
        assert_eq!(n.hosts.replayed_heartbeats, 1);
        assert_eq!(n.hosts.dropped_heartbeats(), 1, "what reaches progress.csv");
        n.step(0, 2);
        assert_eq!(n.drain().1, vec![2]);
        assert!(n.hosts.sim_alive());
    }

    #[test]
    fn a_host_back_with_a_new_session_rejoins_at_the_released_step() {
        for on_lost in [HostLost::Wait, HostLost::Continue] {
            // A silence timeout the test's pauses never reach: only the lost connection counts.
            let mut n = net("rejoin", &["a", "b"], on_lost, Duration::from_secs(30));
            assert_eq!(
                n.hosts.take_join(),
                Some(Join {
                    step: 0,
                    refresh: false
                }),
                "the run's start: every host starts at step 0"
            );
            assert_eq!(n.hosts.take_join(), None, "answered once");
            n.step(0, 1);
            n.step(1, 1);
            assert_eq!(n.drain().1, vec![1]);
            // b's process ends; a reports step 2 and waits (or goes on alone).
            drop(n.sims.remove(1));
            n.step(0, 2);
            let (_, beats) = n.drain();
            let (_, later) = n.drain();
            let released: Vec<u64> = beats.into_iter().chain(later).collect();
            let e = n.hosts.events;
            assert_eq!((e.gone, e.rejoined, e.silent), (1, 0, 0), "{e:?}");
            match on_lost {
                HostLost::Wait => assert!(released.is_empty(), "waiting for b"),
                HostLost::Continue => {
                    assert_eq!(released, vec![2]);
                    assert_eq!(e.dropped, 1);
                }
            }
            let at = if on_lost == HostLost::Wait { 1 } else { 2 };
            // b starts again: a new session under the same name.
            let ep = n.ep.clone();
            let b = open_side(
                &n.id,
                Side::Sim,
                &ZenohConfig::new(Endpoint::Connect(ep), "b"),
            )
            .unwrap();
            b.0.wait_for_peer(Duration::from_secs(20)).unwrap();
            n.sims.push(b);
            // A new session alone (anyone can open one under b's name) lets nobody in; nor does
            // a join request under another key, or b's first one again (sequence number 3).
            let _ = n.drain();
            let seq = n.seq;
            n.send_only_beat(1, shared::JOIN_STEP, seq + 1, &AuthKey::new([7; 32]));
            n.send_only_beat(1, shared::JOIN_STEP, 3, &key());
            let (other, _) = n.drain();
            assert_eq!(
                other.len(),
                1,
                "the forged request goes on to the trainer's count"
            );
            assert_eq!(n.hosts.events.rejoined, 0);
            assert_eq!(n.hosts.replayed_heartbeats, 1);
            assert_eq!(n.hosts.take_join(), None);
            // b asks under the run key: it rejoins.
            n.ask(1);
            let t = Instant::now();
            while n.hosts.events.rejoined == 0 && t.elapsed() < Duration::from_secs(20) {
                let _ = n.drain();
            }
            assert_eq!(n.hosts.events.rejoined, 1);
            assert_eq!(
                n.hosts.take_join(),
                Some(Join {
                    step: at,
                    refresh: true
                }),
                "the trainer sends the policy, the map and step {at}"
            );
            // Its next request (the answer may not have reached it yet) is the same join.
            n.ask(1);
            let _ = n.drain();
            assert_eq!(n.hosts.events.rejoined, 1);
            assert_eq!(n.hosts.take_join(), None, "answered again only after 2 s");
            assert_eq!(n.hosts.active().len(), 2, "b is in the run again");
            // b starts its world at `at`: its first report is step at+1, and that releases it
            // once a has reported it too.
            n.step(1, at + 1);
            let (_, beats) = n.drain();
            if on_lost == HostLost::Wait {
                assert_eq!(beats, vec![2], "a had reported step 2 already");
            } else {
                assert!(beats.is_empty(), "a has not reported step 3");
                n.step(0, 3);
                assert_eq!(n.drain().1, vec![3]);
            }
            assert_eq!(n.hosts.events.gone, 1);
        }
    }

    #[test]
    fn a_lost_host_is_dropped_under_continue_and_waited_for_under_wait() {
        for on_lost in [HostLost::Continue, HostLost::Wait] {
            let mut n = net("lost", &["a", "b"], on_lost, Duration::from_millis(200));
            n.step(0, 1);
            n.step(1, 1);
            assert_eq!(n.drain().1, vec![1]);
            // b goes silent (its process hangs); a reports step 2 and waits.
            n.step(0, 2);
            let (_, beats) = n.drain();
            let (_, later) = n.drain();
            let released: Vec<u64> = beats.into_iter().chain(later).collect();
            match on_lost {
                HostLost::Continue => {
                    assert_eq!(released, vec![2], "b dropped after its silence");
                    assert_eq!(n.hosts.active(), vec!["a".to_string()]);
                }
                HostLost::Wait => {
                    assert!(released.is_empty(), "still waiting for b");
                    assert_eq!(n.hosts.active().len(), 2);
                }
            }
            // a disconnects as well.
            let (_a_tx, _a_rx) = n.sims.remove(0);
            drop((_a_tx, _a_rx));
            let _ = n.drain();
            let _ = n.drain();
            assert_eq!(n.hosts.sim_alive(), on_lost == HostLost::Wait);
        }
    }
}
