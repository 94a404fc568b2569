//! The replay loop: the same code drives agent-core on the host and on the
//! Cortex-M4 image, so the comparison is between two builds of agent-core, not
//! between two loops.
//!
//! After the [`TraceHeader`] the trace carries the robot's `AgentConfig`
//! (postcard, u16 length first; the auth key is the header's). Each step record
//! becomes one `Agent::step`; its result is written as one output record:
//!
//! | size | field |
//! |---|---|
//! | 4 | step (u32, from the sensor record) |
//! | 1 | action |
//! | 1 | source ([`source_code`]) |
//! | 1 | policy action (0xFF: no policy) |
//! | 1 | advised action |
//! | 1 | flags: bit 0 collision controller triggered, bit 1 policy swapped, bit 2 reward present |
//! | 4 | previous reward (f32 bits; 0 when absent) |
//! | 4 | running policy version |
//! | 4 x [`DROP_FIELDS`] | the step's drop counters, in [`drop_counters`] order |
//! | 1 | to-cloud frame count c |
//! | 1 | to-radio frame count r |
//! | (c + r) x (2 + len) | frames: length (u16), envelope bytes; cloud first |
use crate::format::*;
use agent_core::{
    ActionSource, Agent, AgentConfig, DropCounters, Outbox, PolicyStorage, SensorFrame, StepResult,
};
use core::borrow::BorrowMut;
use shared::{AuthKey, Pose2};

/// Largest encoded `AgentConfig` a trace may carry.
pub const MAX_CONFIG_BYTES: usize = 512;
/// Number of drop counters in an output record.
pub const DROP_FIELDS: usize = 17;

/// Output code of an action source (stable across agent-core versions).
pub fn source_code(s: ActionSource) -> u8 {
    match s {
        ActionSource::Policy => 0,
        ActionSource::NoPolicyAdvice => 1,
        ActionSource::Advice => 2,
        ActionSource::Scripted => 3,
        ActionSource::Exploration => 4,
        ActionSource::CollisionController => 5,
        ActionSource::Shield => 6,
        ActionSource::StuckAdvice => 7,
    }
}

/// Source code of the collision controller.
pub const SOURCE_COLLISION_CONTROLLER: u8 = 5;

/// The drop counters in output order.
pub fn drop_counters(d: &DropCounters) -> [u32; DROP_FIELDS] {
    [
        d.truncated,
        d.bad_version,
        d.bad_kind,
        d.wrong_run,
        d.bad_length,
        d.replayed,
        d.bad_auth,
        d.bad_payload,
        d.bad_value,
        d.unexpected_kind,
        d.other_target,
        d.stale_policy,
        d.no_header,
        d.malformed_policy,
        d.bad_blob,
        d.stale_forecast,
        d.encode_failed,
    ]
}

/// Encodes the config block that follows the header (recorder side).
pub fn encode_config(cfg: &AgentConfig, out: &mut [u8]) -> Result<usize, TraceError> {
    let n = postcard::to_slice(cfg, out.get_mut(2..).ok_or(TraceError::Write)?)
        .map_err(|_| TraceError::Write)?
        .len();
    out[..2].copy_from_slice(&(n as u16).to_le_bytes());
    Ok(n + 2)
}

/// Reads the header and the config block; the config gets the header's robot
/// id, run id and key.
pub fn read_start<I: Input>(
    input: &mut Counted<I>,
) -> Result<(TraceHeader, AgentConfig), TraceError> {
    let mut h = [0u8; HEADER_BYTES];
    input.read(&mut h)?;
    let header = TraceHeader::from_bytes(&h)?;
    let mut len = [0u8; 2];
    input.read(&mut len)?;
    let len = u16::from_le_bytes(len) as usize;
    if len > MAX_CONFIG_BYTES {
        return Err(TraceError::BadConfig { at: input.pos });
    }
    let mut buf = [0u8; MAX_CONFIG_BYTES];
    let at = input.pos;
    input.read(&mut buf[..len])?;
    let mut cfg: AgentConfig =
        postcard::from_bytes(&buf[..len]).map_err(|_| TraceError::BadConfig { at })?;
    cfg.robot_id = header.robot;
    cfg.run_id = header.run_id;
    cfg.auth_key = Some(AuthKey::new(header.key));
    Ok((header, cfg))
}

/// Hooks around each `Agent::step` (the image counts instructions here).
pub trait Meter {
    fn before_step(&mut self) {}
    fn after_step(&mut self, _index: u32, _result: &StepResult) {}
}

/// No measurement (host).
pub struct NoMeter;
impl Meter for NoMeter {}

/// What a replay saw (for the test's assertions and the stats file).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Summary {
    pub steps: u32,
    /// Steps whose action came from the collision controller.
    pub cc_overrides: u32,
    /// Steps where the collision controller triggered.
    pub cc_triggered: u32,
    /// Steps whose action the safety shield replaced.
    pub shield_overrides: u32,
    /// Policy swaps.
    pub swaps: u32,
    /// Steps on which a policy chose the action.
    pub policy_steps: u32,
    /// Outbox frames written.
    pub frames_out: u32,
    /// Last running policy version.
    pub last_version: u32,
    /// A* runs over the replay, and why (agent-core's self-advice counters).
    pub plans: u32,
    pub plan_reasons: agent_core::self_advice::PlanReasons,
    /// Cells A* expanded over the replay.
    pub expansions: u32,
}

pub fn frame_of(r: &SensorRecord) -> SensorFrame {
    SensorFrame {
        step: r.step,
        pose: Pose2 {
            x: r.pose[0],
            y: r.pose[1],
            yaw: r.pose[2],
        },
        ranges: r.ranges,
        goal: (r.goal[0], r.goal[1]),
        collided: r.flags & flag::COLLIDED != 0,
        goal_reached: r.flags & flag::GOAL_REACHED != 0,
        episode_start: r.flags & flag::EPISODE_START != 0,
    }
}

/// The step record of a sensor frame (recorder side; the inverse of the replay's conversion).
pub fn record_of(f: &SensorFrame) -> SensorRecord {
    let mut flags = 0;
    if f.collided {
        flags |= flag::COLLIDED;
    }
    if f.goal_reached {
        flags |= flag::GOAL_REACHED;
    }
    if f.episode_start {
        flags |= flag::EPISODE_START;
    }
    SensorRecord {
        step: f.step,
        pose: [f.pose.x, f.pose.y, f.pose.yaw],
        ranges: f.ranges,
        goal: [f.goal.0, f.goal.1],
        flags,
    }
}

fn put<O: Output>(out: &mut O, b: &[u8]) -> Result<(), TraceError> {
    if out.write_all(b) {
        Ok(())
    } else {
        Err(TraceError::Write)
    }
}

/// Writes one output record.
pub fn write_record<O: Output>(
    out: &mut O,
    step: u32,
    r: &StepResult,
    ob: &Outbox,
) -> Result<(), TraceError> {
    let mut head = [0u8; 17 + 4 * DROP_FIELDS + 2];
    head[0..4].copy_from_slice(&step.to_le_bytes());
    head[4] = r.action;
    head[5] = source_code(r.source);
    head[6] = r.policy_action.unwrap_or(0xFF);
    head[7] = r.advised_action;
    head[8] = (r.cc_triggered as u8)
        | ((r.policy_swapped as u8) << 1)
        | ((r.prev_reward.is_some() as u8) << 2)
        | ((r.shielded as u8) << 3);
    head[9..13].copy_from_slice(&r.prev_reward.map(f32::to_bits).unwrap_or(0).to_le_bytes());
    head[13..17].copy_from_slice(&r.policy_version.to_le_bytes());
    for (k, c) in drop_counters(&r.dropped).iter().enumerate() {
        head[17 + 4 * k..21 + 4 * k].copy_from_slice(&c.to_le_bytes());
    }
    let n = head.len();
    head[n - 2] = ob.to_cloud.len() as u8;
    head[n - 1] = ob.to_radio.len() as u8;
    put(out, &head)?;
    for f in ob.to_cloud.iter().chain(ob.to_radio.iter()) {
        put(out, &(f.len() as u16).to_le_bytes())?;
        put(out, f)?;
    }
    Ok(())
}

/// Replays `header.n_steps` step records through `agent`, writing [`OUT_MAGIC`]
/// and one output record per step.
#[allow(clippy::too_many_arguments)]
pub fn replay<I, O, M, P, const B: usize, const S: usize>(
    input: &mut Counted<I>,
    header: &TraceHeader,
    agent: &mut Agent<P, B, S>,
    inbox: &mut Inbox,
    outbox: &mut Outbox,
    out: &mut O,
    meter: &mut M,
) -> Result<Summary, TraceError>
where
    I: Input,
    O: Output,
    M: Meter,
    P: BorrowMut<PolicyStorage<B>>,
{
    put(out, &OUT_MAGIC)?;
    let mut s = Summary::default();
    for index in 0..header.n_steps {
        let rec = read_step(input, index, inbox)?;
        let sensor = frame_of(&rec);
        let mut frames: [&[u8]; MAX_INBOX_FRAMES] = [&[]; MAX_INBOX_FRAMES];
        for (i, f) in frames.iter_mut().enumerate().take(inbox.n) {
            *f = inbox.frame(i);
        }
        meter.before_step();
        let r = agent.step(&sensor, &frames[..inbox.n], outbox);
        meter.after_step(index, &r);
        write_record(out, rec.step, &r, outbox)?;
        s.steps += 1;
        s.cc_overrides += (r.source == ActionSource::CollisionController) as u32;
        s.cc_triggered += r.cc_triggered as u32;
        s.shield_overrides += r.shielded as u32;
        s.swaps += r.policy_swapped as u32;
        s.policy_steps += (r.source == ActionSource::Policy) as u32;
        s.frames_out += (outbox.to_cloud.len() + outbox.to_radio.len()) as u32;
        s.last_version = r.policy_version;
    }
    s.plans = agent.self_advice().plans;
    s.plan_reasons = agent.self_advice().reasons;
    s.expansions = agent.self_advice().expansions();
    Ok(s)
}

/// The two build profiles: policy buffer bytes `B` and map patch side `S` of the
/// `Agent` both the host replay and the image use.
pub mod profile {
    /// Small Cortex-M4 profile: 29-64-64-5 actor (buffers sized for 64-64-64-5), 32-cell patch.
    pub const SMALL_B: usize = agent_core::POLICY_BLOB_SMALL;
    pub const SMALL_S: usize = agent_core::PATCH_SIDE_SMALL;
    /// The paper's profile: 29-512-512-5 actor (buffers sized for 64-512-512-5), 64-cell patch.
    pub const PAPER_B: usize = agent_core::POLICY_BLOB_MAX;
    pub const PAPER_S: usize = agent_core::PATCH_SIDE;
}
