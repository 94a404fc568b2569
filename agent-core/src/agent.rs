//! The robot's step (paper Algorithm 1): sensor frame and received frames in; action and frames out.
//!
//! Order within one step:
//! 1. decode every inbox frame (bad ones are counted by reason and dropped); policy messages go to
//!    the double-buffered [`PolicyStorage`], map tiles to the map patch, forecasts to the neighbour
//!    table (and the priority tag);
//! 2. build the observation s_t;
//! 3. finish the previous step: reward r_{t-1} and the `Transition` (s_{t-1}, a_{t-1}, r_{t-1},
//!    a^j_{t-1}, s_t) to the cloud (line 13-14);
//! 4. actor pi(s_t) (line 5), self-advice a^j (line 6), the driver's choice, advice-guided
//!    exploration, then the collision controller (lines 7-12);
//! 5. the safety shield's check of the action to execute (a deviation, off by default:
//!    [`crate::shield`]);
//! 6. this robot's `PoseForecast` to the radio (Phase 3, line 9), and an `UpdateRequest` after a
//!    collision (line 15-16) or at start-up without a policy.

use crate::collision_controller::{self, Decision, PriorityTag, Situation};
use crate::config::{AgentConfig, Driver, ExploreWith, YieldFrom};
use crate::exploration::Exploration;
use crate::inbox_seqs::InboxSeqs;
use crate::mlp::Mlp;
use crate::neighbours::{Heard, Neighbours, Placement, MAX_NEIGHBOURS};
use crate::observation::{self, goal_distance, heading_error, sanitize_range};
use crate::policy_update::{PolicyEvent, PolicyStorage, POLICY_BLOB_MAX};
use crate::pose_prediction::predict;
use crate::reward::{reward, RewardInput};
use crate::self_advice::{heading_action, SelfAdvice};
use crate::shield;
use crate::standoff::StandOff;
use crate::stuck::Stuck;
use core::borrow::{Borrow, BorrowMut};
use shared::messages::flags;
use shared::quant::MAX_INPUTS;
use shared::{
    Message, Pose2, PoseForecast, Transition, UpdateReason, UpdateRequest, WireError, MAX_FRAME,
    N_BEAMS, OBS_DIM,
};

/// Default side of the map patch in cells (64 x 0.075 m = 4.8 m, the paper-profile build).
pub const PATCH_SIDE: usize = 64;
/// Patch side of the small Cortex-M4 profile (32 x 0.075 m = 2.4 m).
pub const PATCH_SIDE_SMALL: usize = 32;

/// One encoded envelope frame.
pub type Frame = heapless::Vec<u8, MAX_FRAME>;

/// What the robot senses at one control step (docs/architecture.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFrame {
    /// Robot-local control step.
    pub step: u32,
    /// Odometry (world frame).
    pub pose: Pose2,
    /// Metres, beam k at k * 15 degrees CCW from the heading, max 3.5.
    pub ranges: [f32; N_BEAMS],
    /// Current goal, world frame.
    pub goal: (f32, f32),
    /// Bumper: set in the frame after a collision.
    pub collided: bool,
    /// Set in the frame right after reaching the goal (the goal is already the new one).
    pub goal_reached: bool,
    /// First frame of an episode (after reset).
    pub episode_start: bool,
}

/// Frames the robot wants sent after a step.
#[derive(Debug, Clone, Default)]
pub struct Outbox {
    /// To the cloud: the previous step's transition, an update request.
    pub to_cloud: heapless::Vec<Frame, 2>,
    /// To the neighbours over the radio: this robot's pose forecast.
    pub to_radio: heapless::Vec<Frame, 1>,
}

impl Outbox {
    pub const fn new() -> Self {
        Outbox {
            to_cloud: heapless::Vec::new(),
            to_radio: heapless::Vec::new(),
        }
    }
    pub fn clear(&mut self) {
        self.to_cloud.clear();
        self.to_radio.clear();
    }
}

/// Who chose the executed action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSource {
    /// The actor pi(s_t).
    Policy,
    /// Driver `Policy` but no policy has arrived yet: the self-advice action.
    NoPolicyAdvice,
    /// Driver `Advice`.
    Advice,
    /// Driver `Policy`, but the policy made no progress for `AdviceConfig::stuck_steps` steps:
    /// the self-advice action (tests and deployment only, `crate::stuck`).
    StuckAdvice,
    /// Driver `ScriptedGoToGoal`.
    Scripted,
    /// Exploration executed a^j or a random action (and every action of `Driver::Random`).
    Exploration,
    /// The Phase 3 collision controller replaced the action.
    CollisionController,
    /// The safety shield replaced the action (`ShieldConfig::on`).
    Shield,
}

/// Counters of dropped or ignored inbox frames, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DropCounters {
    pub truncated: u32,
    pub bad_version: u32,
    pub bad_kind: u32,
    pub wrong_run: u32,
    pub bad_length: u32,
    /// Tag under another key (forged, or corrupted).
    pub bad_auth: u32,
    pub bad_payload: u32,
    pub bad_value: u32,
    /// Decoded fine but a kind a robot does not take (transition, update request, heartbeat).
    pub unexpected_kind: u32,
    /// Policy for another robot's `target`.
    pub other_target: u32,
    /// Policy header/chunk not newer than the running or assembling one (replay, old).
    pub stale_policy: u32,
    /// Chunk without its header.
    pub no_header: u32,
    /// Inconsistent policy header or chunk.
    pub malformed_policy: u32,
    /// Complete policy whose hash or blob check failed.
    pub bad_blob: u32,
    /// Forecast older than the one held, or the table is full.
    pub stale_forecast: u32,
    /// Our own frames could not be encoded (should stay 0; no key configured counts here).
    pub encode_failed: u32,
    /// Sequence number not newer than the last taken from its sender (a replay), or a
    /// forecast from a robot beyond the `inbox_seqs` table.
    pub replayed: u32,
}

impl DropCounters {
    /// All zero (`const`).
    pub const ZERO: DropCounters = DropCounters {
        truncated: 0,
        bad_version: 0,
        bad_kind: 0,
        wrong_run: 0,
        bad_length: 0,
        bad_auth: 0,
        bad_payload: 0,
        bad_value: 0,
        unexpected_kind: 0,
        other_target: 0,
        stale_policy: 0,
        no_header: 0,
        malformed_policy: 0,
        bad_blob: 0,
        stale_forecast: 0,
        encode_failed: 0,
        replayed: 0,
    };

    fn wire(&mut self, e: WireError) {
        let c = match e {
            WireError::Truncated => &mut self.truncated,
            WireError::BadVersion(_) => &mut self.bad_version,
            WireError::BadKind(_) => &mut self.bad_kind,
            WireError::WrongRun => &mut self.wrong_run,
            WireError::BadLength => &mut self.bad_length,
            WireError::BadAuth => &mut self.bad_auth,
            WireError::BadPayload => &mut self.bad_payload,
            WireError::BadValue => &mut self.bad_value,
            WireError::BufferTooSmall => &mut self.encode_failed,
        };
        *c = c.saturating_add(1);
    }

    /// Frames rejected as not genuine or not current: every wire error and every replay
    /// (the counts a run reports; `other_target`, `stale_*` and the like are normal traffic).
    pub fn rejected(&self) -> u32 {
        [
            self.truncated,
            self.bad_version,
            self.bad_kind,
            self.wrong_run,
            self.bad_length,
            self.bad_auth,
            self.bad_payload,
            self.bad_value,
            self.replayed,
        ]
        .iter()
        .fold(0u32, |a, b| a.saturating_add(*b))
    }

    /// Total of all counters: the rejected frames plus the normal traffic dropped.
    pub fn total(&self) -> u32 {
        [
            self.unexpected_kind,
            self.other_target,
            self.stale_policy,
            self.no_header,
            self.malformed_policy,
            self.bad_blob,
            self.stale_forecast,
            self.encode_failed,
        ]
        .iter()
        .fold(self.rejected(), |a, b| a.saturating_add(*b))
    }

    fn add(&mut self, o: &DropCounters) {
        macro_rules! acc { ($($f:ident),*) => { $( self.$f = self.$f.saturating_add(o.$f); )* } }
        acc!(
            truncated,
            bad_version,
            bad_kind,
            wrong_run,
            bad_length,
            bad_auth,
            bad_payload,
            bad_value,
            unexpected_kind,
            other_target,
            stale_policy,
            no_header,
            malformed_policy,
            bad_blob,
            stale_forecast,
            encode_failed,
            replayed
        );
    }
}

/// What one step decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// Action to execute (0..5) for one control period.
    pub action: u8,
    pub source: ActionSource,
    /// pi(s_t) if a policy runs.
    pub policy_action: Option<u8>,
    /// The self-advice action a^j.
    pub advised_action: u8,
    /// The collision controller was triggered this step.
    pub cc_triggered: bool,
    /// The safety shield replaced the action this step (`source` is then `Shield`).
    pub shielded: bool,
    /// Reward of the previous step (sent in the transition), if there was one.
    pub prev_reward: Option<f32>,
    /// Frames dropped this step, by reason.
    pub dropped: DropCounters,
    /// The policy version running after this step's updates (0 = none).
    pub policy_version: u32,
    /// A new policy was swapped in this step.
    pub policy_swapped: bool,
}

/// The previous step, kept until the next frame completes its transition.
#[derive(Debug, Clone, Copy)]
struct Pending {
    step: u32,
    obs: [f32; OBS_DIM],
    action: u8,
    policy_action: u8,
    advised: u8,
    flags: u8,
    pose: Pose2,
    ranges_mm: [u16; N_BEAMS],
    goal: (f32, f32),
    goal_dist: f32,
    goal_dist0: f32,
    policy_version: u32,
}

/// The robot. `P`: how the policy storage is held (`&'static mut PolicyStorage<B>` on the MCU,
/// `Box<PolicyStorage<B>>` on a host; anything that `BorrowMut`s it); `B`: bytes per policy buffer;
/// `S`: map patch side in cells; `C`: coarse global grid side (0: no global planning,
/// [`crate::global_plan`]).
pub struct Agent<
    P,
    const B: usize = POLICY_BLOB_MAX,
    const S: usize = PATCH_SIDE,
    const C: usize = 0,
> where
    P: BorrowMut<PolicyStorage<B>>,
{
    cfg: AgentConfig,
    policy: P,
    mlp: Mlp,
    advice: SelfAdvice<S, C>,
    neighbours: Neighbours,
    tag: PriorityTag,
    standoff: StandOff,
    /// Advice when the policy is stuck (`AdviceConfig::stuck_steps`).
    stuck: Stuck,
    /// Consecutive rotations in place executed, and steps of shield unsticking left
    /// (`ShieldConfig::unstick_steps`).
    rotations: u16,
    unstick_left: u16,
    explore: Exploration,
    pending: Option<Pending>,
    prev_action: u8,
    episode: u32,
    episode_step: u32,
    started: bool,
    goal: (f32, f32),
    goal_dist0: f32,
    /// The envelope counter of this robot's frames (from 1 at boot).
    seq: u64,
    inbox_seqs: InboxSeqs,
    asked_startup: bool,
    totals: DropCounters,
}

fn ranges_mm(r: &[f32; N_BEAMS], max: f32) -> [u16; N_BEAMS] {
    core::array::from_fn(|k| {
        let v = crate::fmath::round(sanitize_range(r[k], max) * 1000.0);
        v.clamp(0.0, u16::MAX as f32) as u16
    })
}

/// The scripted go-to-goal controller (tests, benchmarks): turns toward the goal, ignores obstacles.
pub fn go_to_goal(pose: &Pose2, goal: (f32, f32)) -> u8 {
    let e = heading_error(pose, goal);
    if !e.is_finite() {
        2
    } else if e > 0.4 {
        0
    } else if e > 0.1 {
        1
    } else if e < -0.4 {
        4
    } else if e < -0.1 {
        3
    } else {
        2
    }
}

impl<P: BorrowMut<PolicyStorage<B>>, const B: usize, const S: usize, const C: usize>
    Agent<P, B, S, C>
{
    /// A robot with the policy `storage` (normally empty: no policy yet). `const`, so a firmware
    /// image can place the whole agent in a `static` (no stack copy of its ~20-70 KB at start-up).
    pub const fn new(cfg: AgentConfig, storage: P) -> Self {
        let explore = Exploration::new(
            cfg.explore.on && !cfg.eval,
            cfg.explore.eps0,
            cfg.explore.decay,
            cfg.explore.eps_min,
            cfg.seed ^ ((cfg.robot_id as u64) << 32),
        );
        Agent {
            cfg,
            policy: storage,
            mlp: Mlp::new(),
            advice: SelfAdvice::new(),
            neighbours: Neighbours::new(),
            tag: PriorityTag(true),
            standoff: StandOff::new(),
            stuck: Stuck::new(),
            rotations: 0,
            unstick_left: 0,
            explore,
            pending: None,
            prev_action: 2,
            episode: 0,
            episode_step: 0,
            started: false,
            goal: (0.0, 0.0),
            goal_dist0: 1.0,
            seq: 0,
            inbox_seqs: InboxSeqs::new(),
            asked_startup: false,
            totals: DropCounters::ZERO,
        }
    }

    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }
    /// Running policy version (0 = none).
    pub fn policy_version(&self) -> u32 {
        Borrow::<PolicyStorage<B>>::borrow(&self.policy).version()
    }
    /// Installs a policy blob directly (local evaluation, tests).
    pub fn install_policy(&mut self, blob: &[u8], version: u32) -> Result<(), PolicyEvent> {
        self.policy.borrow_mut().install(blob, version)
    }
    /// Cumulative drop counters.
    pub fn dropped_total(&self) -> DropCounters {
        self.totals
    }
    /// This robot's Phase 3 priority tag.
    pub fn priority(&self) -> bool {
        self.tag.0
    }
    /// Current exploration probability.
    pub fn epsilon(&self) -> f32 {
        self.explore.eps
    }
    pub fn episode(&self) -> u32 {
        self.episode
    }
    pub fn neighbours(&self) -> &Neighbours {
        &self.neighbours
    }
    pub fn self_advice(&self) -> &SelfAdvice<S, C> {
        &self.advice
    }

    /// Forgets what it knew of the world it was in: the self-advice map patch and plan, and the
    /// neighbours' forecasts. Its policy, exploration rate and counters stay. For a robot moved
    /// into another world (training on generated worlds).
    pub fn forget_map(&mut self) {
        self.advice = SelfAdvice::new();
        self.neighbours = Neighbours::new();
    }

    /// Numbers this robot's next frames from `seq` on (never backwards). A robot that boots
    /// into a running run (its host restarted) would otherwise count from 1 again, below what its
    /// previous life sent, and the cloud would drop its frames as replays; its host starts it at
    /// the host's start time instead (`transport::host_seq_start`, docs/wire.md, "Replays").
    pub fn count_from(&mut self, seq: u64) {
        self.seq = self.seq.max(seq.saturating_sub(1));
    }

    fn next_seq(&mut self) -> u64 {
        self.seq = self.seq.saturating_add(1);
        self.seq
    }

    /// Encodes `msg` as a new frame at the end of `dst` (in place: no 1 KB frame is returned or
    /// copied). The frame is first sized for a small message and grown to [`MAX_FRAME`] only if
    /// the encoder needs it, so the common frames do not clear 1,152 bytes each.
    fn encode_into<const N: usize>(
        &mut self,
        msg: &Message,
        dst: &mut heapless::Vec<Frame, N>,
        dropped: &mut DropCounters,
    ) {
        /// Enough for a transition (334 B, wire protocol 2), forecast and update request frames.
        const FIRST_TRY: usize = 512;
        let seq = self.next_seq();
        if dst.push(Frame::new()).is_err() {
            dropped.encode_failed = dropped.encode_failed.saturating_add(1);
            return;
        }
        let (run_id, key) = (self.cfg.run_id, self.cfg.auth_key);
        let ok = match (dst.last_mut(), key.as_ref()) {
            (Some(f), Some(key)) => {
                let mut res = Err(WireError::BufferTooSmall);
                for size in [FIRST_TRY.min(MAX_FRAME), MAX_FRAME] {
                    f.clear();
                    if f.resize(size, 0).is_err() {
                        break;
                    }
                    res = shared::encode(msg, run_id, seq, key, f);
                    if res != Err(WireError::BufferTooSmall) {
                        break;
                    }
                }
                match res {
                    Ok(n) => {
                        f.truncate(n);
                        true
                    }
                    Err(_) => false,
                }
            }
            _ => false,
        };
        if !ok {
            dst.pop();
            dropped.encode_failed = dropped.encode_failed.saturating_add(1);
        }
    }

    fn handle_inbox(
        &mut self,
        step: u32,
        here: (f32, f32),
        inbox: &[&[u8]],
        d: &mut DropCounters,
    ) -> bool {
        let me = self.cfg.robot_id;
        let mut swapped = false;
        for bytes in inbox {
            let Some(key) = self.cfg.auth_key.as_ref() else {
                d.wire(WireError::BadAuth);
                continue;
            };
            // A neighbour's forecast, every step from each: decoded on its own, without building
            // a whole `Message` (same checks, same counters).
            if shared::envelope::claimed_kind(bytes) == Some(shared::Kind::PoseForecast) {
                self.on_forecast_frame(bytes, step, here, d);
                continue;
            }
            let msg = match shared::decode(bytes, self.cfg.run_id, key) {
                Ok((h, m)) if self.inbox_seqs.fresh(&h, &m) => m,
                Ok(_) => {
                    d.replayed = d.replayed.saturating_add(1);
                    continue;
                }
                Err(e) => {
                    d.wire(e);
                    continue;
                }
            };
            let ev = match &msg {
                Message::PolicyHeader(h) => Some(self.policy.borrow_mut().on_header(h, me)),
                Message::PolicyChunk(c) => Some(self.policy.borrow_mut().on_chunk(c, me)),
                Message::MapTile(t) => {
                    self.advice.on_tile(t, &self.cfg);
                    None
                }
                Message::PoseForecast(f) => {
                    self.on_forecast(f, step, here, d);
                    None
                }
                Message::Transition(_) | Message::UpdateRequest(_) | Message::Heartbeat(_) => {
                    d.unexpected_kind = d.unexpected_kind.saturating_add(1);
                    None
                }
            };
            match ev {
                Some(PolicyEvent::Swapped(_)) => swapped = true,
                Some(PolicyEvent::OtherTarget) => d.other_target = d.other_target.saturating_add(1),
                Some(PolicyEvent::Stale) => d.stale_policy = d.stale_policy.saturating_add(1),
                Some(PolicyEvent::NoHeader) => d.no_header = d.no_header.saturating_add(1),
                Some(PolicyEvent::Malformed) => {
                    d.malformed_policy = d.malformed_policy.saturating_add(1)
                }
                Some(PolicyEvent::BadBlob) => d.bad_blob = d.bad_blob.saturating_add(1),
                _ => {}
            }
        }
        swapped
    }

    /// A frame claiming to be a forecast: `shared::envelope::decode_forecast`'s checks and
    /// counters, with one shortcut. A well-formed forecast of a robot that the neighbour table
    /// would refuse (a new robot, the table full of nearer ones: [`Placement::Full`]) is dropped
    /// before its tag is computed, the MAC being most of a forecast's cost in a crowd. Dropping
    /// is always safe, and the claimed bytes decide nothing else: the table and the replay
    /// state are left as they are (`InboxSeqs::forecast_would_be_fresh` says why not advancing
    /// the sender's number is safe). The frame is counted as the authentic frame would be:
    /// `replayed` if its number is not fresh, else `stale_forecast`; a forged one is counted the
    /// same way, not as `bad_auth`.
    fn on_forecast_frame(
        &mut self,
        bytes: &[u8],
        step: u32,
        here: (f32, f32),
        d: &mut DropCounters,
    ) {
        let frame = match shared::envelope::open_forecast(bytes, self.cfg.run_id) {
            Ok(frame) => frame,
            Err(e) => return d.wire(e),
        };
        let me = self.cfg.robot_id;
        let place = frame.claimed().map(|(h, f)| {
            let p = self.neighbours.place(f, me, here);
            if p == Placement::Full {
                let c = if self.inbox_seqs.forecast_would_be_fresh(h, f) {
                    &mut d.stale_forecast
                } else {
                    &mut d.replayed
                };
                *c = c.saturating_add(1);
            }
            p
        });
        if place == Some(Placement::Full) {
            return;
        }
        let verified = match self.cfg.auth_key.as_ref() {
            Some(key) => frame.verify(key),
            None => Err(WireError::BadAuth),
        };
        match verified {
            Ok((h, f)) if self.inbox_seqs.fresh_forecast(&h, &f) => {
                // `place` is for these very bytes and the table has not changed since.
                let heard = match place {
                    Some(p) => self.neighbours.put(p, &f, step),
                    None => self.neighbours.hear(&f, me, step, here),
                };
                self.on_heard(heard, d);
            }
            Ok(_) => d.replayed = d.replayed.saturating_add(1),
            Err(e) => d.wire(e),
        }
    }

    /// A fresh, authenticated neighbour forecast: into the neighbour table (and the priority tag).
    fn on_forecast(&mut self, f: &PoseForecast, step: u32, here: (f32, f32), d: &mut DropCounters) {
        let heard = self.neighbours.hear(f, self.cfg.robot_id, step, here);
        self.on_heard(heard, d);
    }

    /// The priority tag and the counters after the neighbour table heard a forecast.
    fn on_heard(&mut self, heard: Heard, d: &mut DropCounters) {
        match heard {
            Heard::Updated { flipped_off: true } => self.tag.on_neighbour_gave_up(),
            Heard::Updated { .. } => {}
            Heard::Ignored | Heard::Full => d.stale_forecast = d.stale_forecast.saturating_add(1),
        }
    }

    /// One control step (Algorithm 1). Never panics, for any frame and any inbox bytes. The
    /// phases run in the order of the module doc, one method each.
    pub fn step(&mut self, frame: &SensorFrame, inbox: &[&[u8]], out: &mut Outbox) -> StepResult {
        out.clear();
        let mut dropped = DropCounters::default();
        let here = (frame.pose.x, frame.pose.y);
        let swapped = self.handle_inbox(frame.step, here, inbox, &mut dropped);
        self.neighbours
            .expire(frame.step, self.cfg.collision.neighbour_timeout_steps);
        self.begin(frame);
        let obs = self.observe(frame);
        let prev_reward = self.finish_previous(frame, &obs, out, &mut dropped);
        let policy_action = self.act(&obs);
        let advised = self.advise(frame, policy_action);
        let mut d = self.choose(frame, policy_action, advised);
        self.collision_control(frame, &mut d);
        // Outside Table I only where the shield rotates (below); an unknown index drives straight.
        if (d.action as usize) >= shared::N_ACTIONS {
            d.action = shared::actions::STRAIGHT;
        }
        let shield_pick = self.shield(frame, d.action, advised);
        if let Some(a) = shield_pick {
            d.action = a;
            d.source = ActionSource::Shield;
        }
        self.count_rotations(d.action);
        self.send_forecast(frame, d.action, out, &mut dropped);
        self.request_update(frame, out, &mut dropped);
        self.keep_pending(frame, obs, &d, policy_action, advised);
        self.prev_action = d.action;
        self.episode_step = self.episode_step.saturating_add(1);
        self.totals.add(&dropped);
        StepResult {
            action: d.action,
            source: d.source,
            policy_action,
            advised_action: advised,
            cc_triggered: d.cc_triggered,
            shielded: shield_pick.is_some(),
            prev_reward,
            dropped,
            policy_version: self.policy_version(),
            policy_swapped: swapped,
        }
    }

    /// Episode and goal bookkeeping: a new episode resets the step count, the previous action and
    /// the self-advice state; a goal reached clears the priority tag; a new goal sets d_0.
    fn begin(&mut self, frame: &SensorFrame) {
        let pose = frame.pose;
        if frame.episode_start || !self.started {
            if self.started {
                self.explore.end_episode();
                self.episode = self.episode.wrapping_add(1);
            }
            self.started = true;
            self.episode_step = 0;
            self.prev_action = 2;
            self.advice.reset();
        }
        if frame.goal_reached {
            self.tag.on_goal_reached();
        }
        let goal_changed = frame.goal != self.goal;
        if frame.episode_start || frame.goal_reached || goal_changed || self.episode_step == 0 {
            self.goal = frame.goal;
            let d0 = goal_distance(&pose, frame.goal);
            self.standoff.restart(d0);
            self.stuck.restart(d0);
            self.goal_dist0 = if d0.is_finite() && d0 > 1e-3 { d0 } else { 1.0 };
        }
    }

    /// The point the observation's heading entry and the reward's heading term face for `goal`:
    /// the global route's waypoint of the last self-advice step with `AdviceConfig::route_heading`
    /// (and self-advice and global planning on), else the goal (the paper).
    fn heading_target(&self, goal: (f32, f32)) -> (f32, f32) {
        let a = &self.cfg.advice;
        if a.route_heading && a.global_plan && a.on {
            self.advice.route_target(goal)
        } else {
            goal
        }
    }

    /// The observation s_t (docs/architecture.md), with the nearest neighbour's forecast.
    fn observe(&self, frame: &SensorFrame) -> [f32; OBS_DIM] {
        let pose = frame.pose;
        let mut own_pred_probe = (pose.x, pose.y);
        if !own_pred_probe.0.is_finite() || !own_pred_probe.1.is_finite() {
            own_pred_probe = (0.0, 0.0);
        }
        let nearest = self.neighbours.nearest_pred(own_pred_probe);
        observation::build(
            &pose,
            &frame.ranges,
            frame.goal,
            self.heading_target(frame.goal),
            self.goal_dist0,
            nearest,
            self.cfg.world.max_range,
        )
    }

    /// Finishes the previous step (s_{t-1}, a_{t-1}, r_{t-1}, a^j_{t-1}, s_t): its reward from this
    /// frame and its `Transition` to the cloud (lines 13-14). Returns r_{t-1}, if there was a step.
    fn finish_previous(
        &mut self,
        frame: &SensorFrame,
        obs: &[f32; OBS_DIM],
        out: &mut Outbox,
        dropped: &mut DropCounters,
    ) -> Option<f32> {
        let cfg = self.cfg;
        let pose = frame.pose;
        let p = self.pending.take()?;
        let timeout = self.episode_step >= cfg.world.episode_steps;
        let reset_without_done = frame.episode_start;
        let mut fl = p.flags;
        if frame.collided {
            fl |= flags::COLLISION | flags::DONE;
        }
        if frame.goal_reached {
            fl |= flags::GOAL;
        }
        if timeout || (reset_without_done && !frame.collided) {
            fl |= flags::TIMEOUT | flags::DONE;
        }
        let min_beam = frame.ranges.iter().fold(cfg.world.max_range, |m, r| {
            crate::fmath::min(m, sanitize_range(*r, cfg.world.max_range))
        });
        let r = reward(
            &cfg.reward,
            &RewardInput {
                d_prev: p.goal_dist,
                // After a reset the pose jumped: no progress term.
                d: if frame.episode_start {
                    p.goal_dist
                } else {
                    goal_distance(&pose, p.goal)
                },
                d0: p.goal_dist0,
                heading_error: heading_error(&pose, self.heading_target(p.goal)),
                min_beam,
                collided: frame.collided,
                goal_reached: frame.goal_reached,
                episode_step: self.episode_step,
                episode_steps: cfg.world.episode_steps,
                action: p.action,
                advised: p.advised,
            },
        );
        let t = Transition {
            robot: cfg.robot_id,
            step: p.step,
            episode: self.episode.wrapping_sub(frame.episode_start as u32),
            obs: p.obs,
            next_obs: *obs,
            action: p.action,
            policy_action: p.policy_action,
            advised_action: p.advised,
            reward: r,
            flags: fl,
            pose: p.pose,
            ranges_mm: p.ranges_mm,
            policy_version: p.policy_version,
        };
        if t.pose.is_finite() {
            self.encode_into(&Message::Transition(t), &mut out.to_cloud, dropped);
        }
        Some(r)
    }

    /// The actor pi(s_t) (line 5), if a policy runs.
    fn act(&mut self, obs: &[f32; OBS_DIM]) -> Option<u8> {
        let view = Borrow::<PolicyStorage<B>>::borrow(&self.policy).active()?;
        let mut x = [0i16; MAX_INPUTS];
        let n = view.inputs().min(MAX_INPUTS);
        observation::to_fixed(obs, view.input_shift(), &mut x[..n]);
        self.mlp.act(&view, &x[..n]).map(|(a, _)| a)
    }

    /// Self-advice a^j (Phase 2, line 6), with the neighbours' predicted positions as temporary
    /// obstacles; without self-advice the driver's own action stands in for it.
    fn advise(&mut self, frame: &SensorFrame, policy_action: Option<u8>) -> u8 {
        let cfg = self.cfg;
        let pose = frame.pose;
        let mut preds = [(0f32, 0f32); MAX_NEIGHBOURS];
        let mut np = 0;
        for n in self.neighbours.iter() {
            if np < MAX_NEIGHBOURS {
                preds[np] = n.pred;
                np += 1;
            }
        }
        if cfg.advice.on {
            return self
                .advice
                .advise(&cfg, &pose, &frame.ranges, frame.goal, &preds[..np]);
        }
        match cfg.driver {
            Driver::ScriptedGoToGoal | Driver::Orca | Driver::OrcaUnicycle => {
                go_to_goal(&pose, frame.goal)
            }
            _ => policy_action.unwrap_or_else(|| {
                heading_action(
                    heading_error(&pose, frame.goal),
                    cfg.advice.turn_threshold_rad,
                    cfg.world.control_period_s,
                )
            }),
        }
    }

    /// The driver's choice, then advice-guided (or random) exploration (line 7).
    fn choose(&mut self, frame: &SensorFrame, policy_action: Option<u8>, advised: u8) -> Decided {
        let cfg = self.cfg;
        // A recovery of the deployed robot (tests), not part of what training explores.
        let stuck = cfg.advice.on && cfg.eval && cfg.driver == Driver::Policy && {
            let here = (frame.pose.x, frame.pose.y);
            let crowded = cfg.advice.stuck_crowd_m > 0.0
                && self.neighbours.nearest_pred(here).is_some_and(|q| {
                    crate::observation::hypot(q.0 - here.0, q.1 - here.1) < cfg.advice.stuck_crowd_m
                });
            self.stuck
                .update(&cfg.advice, goal_distance(&frame.pose, self.goal), crowded)
        };
        let (action, source) = match cfg.driver {
            Driver::Policy => match policy_action {
                Some(_) if stuck => (advised, ActionSource::StuckAdvice),
                Some(a) => (a, ActionSource::Policy),
                None => (advised, ActionSource::NoPolicyAdvice),
            },
            Driver::Advice => (advised, ActionSource::Advice),
            Driver::ScriptedGoToGoal | Driver::Orca | Driver::OrcaUnicycle => {
                (go_to_goal(&frame.pose, frame.goal), ActionSource::Scripted)
            }
            Driver::Random => (
                self.explore.random_action(shared::N_ACTIONS as u8),
                ActionSource::Exploration,
            ),
        };
        let mut d = Decided {
            action,
            source,
            chosen: action,
            flags: 0,
            cc_triggered: false,
        };
        if cfg.driver == Driver::Policy
            && policy_action.is_some()
            && !cfg.eval
            && self.explore.explore_now()
        {
            d.action = match cfg.explore.with {
                ExploreWith::Advice => advised,
                ExploreWith::Random => self.explore.random_action(shared::N_ACTIONS as u8),
            };
            d.source = ActionSource::Exploration;
            d.flags |= flags::EXPLORED;
        }
        d
    }

    /// The Phase 3 collision controller (lines 8-12).
    /// With `collision.standoff_steps`, stand-offs are detected and broken here
    /// ([`crate::standoff`]).
    fn collision_control(&mut self, frame: &SensorFrame, d: &mut Decided) {
        let cfg = self.cfg;
        if !cfg.collision.on {
            return;
        }
        let grid = &self.advice.global.grid;
        let (cell_m, reach, grow) = (
            cfg.map.cell_m,
            cfg.collision.passage_reach,
            cfg.collision.passage_grow,
        );
        let in_passage = move |p: (f32, f32)| grid.in_passage(p, cell_m, reach, grow);
        let (narrow_reach, narrow_grow) = (
            cfg.collision.closing_only_reach,
            cfg.collision.closing_only_grow,
        );
        let in_narrow = move |p: (f32, f32)| grid.in_passage(p, cell_m, narrow_reach, narrow_grow);
        let s = Situation {
            pose: frame.pose,
            prev_action: self.prev_action,
            chosen: d.action,
            ranges: &frame.ranges,
            max_range: cfg.world.max_range,
            t_a: cfg.collision.t_a,
            safe_distance: cfg.collision.safe_distance,
            me: cfg.robot_id,
            tag: self.tag,
            neighbours: &self.neighbours,
            guard: collision_controller::WallGuard::of(&cfg),
            closing_only: cfg.collision.closing_only,
            // The yielded-to neighbours alone only where the shield keeps the robot off the rest.
            yield_from: if cfg.shield.on {
                cfg.collision.yield_from
            } else {
                YieldFrom::All
            },
            passage: if reach > 0 && grid.is_known() {
                Some(collision_controller::Passage {
                    here: in_passage((frame.pose.x, frame.pose.y)),
                    at: &in_passage,
                })
            } else {
                None
            },
            narrow: if cfg.collision.closing_only && narrow_reach > 0 && grid.is_known() {
                Some(collision_controller::Passage {
                    here: in_narrow((frame.pose.x, frame.pose.y)),
                    at: &in_narrow,
                })
            } else {
                None
            },
            goal: self.goal,
            keep_right: cfg.collision.keep_right,
        };
        let v = collision_controller::verdict(&s);
        let goal_m = goal_distance(&frame.pose, self.goal);
        if let Some(tag) = self.standoff.update(&cfg.collision, &v, self.tag.0, goal_m) {
            self.tag.0 = tag;
        }
        if let Decision::Override(a) = v.decision {
            d.cc_triggered = true;
            if a != d.action {
                d.flags |= flags::CC_OVERRIDE;
            }
            d.action = a;
            d.source = ActionSource::CollisionController;
        }
    }

    /// The safety shield: the last check of the action to execute (deviation, `shield` module
    /// doc). `Some(replacement)` when `action` is unsafe.
    fn shield(&self, frame: &SensorFrame, action: u8, advised: u8) -> Option<u8> {
        let cfg = &self.cfg;
        let known = shield::PatchObstacles {
            patch: &self.advice.patch,
            cell_m: cfg.map.cell_m,
            occ_ratio: cfg.map.occ_ratio,
        };
        let sensed = shield::Sensed {
            pose: frame.pose,
            ranges: &frame.ranges,
            neighbours: &self.neighbours,
            now: frame.step,
            known: Some(&known),
            unstick: self.unstick_left > 0,
            // Self-advice's plan, not its stand-in when advice is off.
            advised: cfg.advice.on.then_some(advised),
        };
        shield::replace(cfg, &sensed, action, self.prev_action)
    }

    /// Counts the rotations in place for the shield's unsticking (`ShieldConfig::unstick_steps`):
    /// after that many in a row, that many steps of unsticking.
    fn count_rotations(&mut self, action: u8) {
        let t = self.cfg.shield.unstick_steps;
        self.unstick_left = self.unstick_left.saturating_sub(1);
        let rotation =
            action == shared::actions::ROTATE_LEFT || action == shared::actions::ROTATE_RIGHT;
        self.rotations = if rotation {
            self.rotations.saturating_add(1)
        } else {
            0
        };
        if t > 0 && self.rotations >= t {
            self.unstick_left = t;
            self.rotations = 0;
        }
    }

    /// This robot's pose forecast to the neighbours (Phase 3, line 9).
    fn send_forecast(
        &mut self,
        frame: &SensorFrame,
        action: u8,
        out: &mut Outbox,
        dropped: &mut DropCounters,
    ) {
        let pose = frame.pose;
        let pred = predict(pose, self.prev_action, action, self.cfg.collision.t_a);
        if pose.is_finite() && pred.is_finite() {
            let f = PoseForecast {
                robot: self.cfg.robot_id,
                step: frame.step,
                x: pose.x,
                y: pose.y,
                pred_x: pred.x,
                pred_y: pred.y,
                priority: self.tag.0,
            };
            self.encode_into(&Message::PoseForecast(f), &mut out.to_radio, dropped);
        }
    }

    /// An update request after a collision (lines 15-16), or once at start-up without a policy.
    fn request_update(
        &mut self,
        frame: &SensorFrame,
        out: &mut Outbox,
        dropped: &mut DropCounters,
    ) {
        let reason = if frame.collided {
            Some(UpdateReason::Collision)
        } else if self.cfg.driver == Driver::Policy
            && self.policy_version() == 0
            && !self.asked_startup
        {
            self.asked_startup = true;
            Some(UpdateReason::Startup)
        } else {
            None
        };
        if let Some(reason) = reason {
            let m = Message::UpdateRequest(UpdateRequest {
                robot: self.cfg.robot_id,
                reason,
                have_version: self.policy_version(),
            });
            self.encode_into(&m, &mut out.to_cloud, dropped);
        }
    }

    /// Keeps this step until s_{t+1} arrives. (A terminal step's frame is already the first of the
    /// next episode, so there is always a pending step.)
    fn keep_pending(
        &mut self,
        frame: &SensorFrame,
        obs: [f32; OBS_DIM],
        d: &Decided,
        policy_action: Option<u8>,
        advised: u8,
    ) {
        let pose = frame.pose;
        self.pending = Some(Pending {
            step: frame.step,
            obs,
            // A rotation in place is not an action of the policy (`shared::actions`).
            action: shared::actions::learner_action(d.action),
            policy_action: policy_action.unwrap_or(d.chosen),
            advised,
            flags: d.flags,
            pose,
            ranges_mm: ranges_mm(&frame.ranges, self.cfg.world.max_range),
            goal: frame.goal,
            goal_dist: goal_distance(&pose, frame.goal),
            goal_dist0: self.goal_dist0,
            policy_version: self.policy_version(),
        });
    }
}

/// The action of one step as the phases decide it.
struct Decided {
    /// The action to execute so far.
    action: u8,
    source: ActionSource,
    /// The driver's choice before exploration and the collision controller.
    chosen: u8,
    /// Transition flags (explored, collision-controller override).
    flags: u8,
    cc_triggered: bool,
}
