//! Agent::step end to end within agent-core: frames in, frames out, policy over the wire, and
//! "never panics" on arbitrary inbox bytes and sensor values.

mod common;

use agent_core::{
    ActionSource, Agent, AgentConfig, Driver, Outbox, PolicyStorage, SensorFrame, POLICY_BLOB_SMALL,
};
use proptest::prelude::*;
use shared::envelope::HEADER_LEN;
use shared::messages::flags;
use shared::{AuthKey, Message, Pose2, PoseForecast, ALL_ROBOTS, MAX_FRAME, N_ACTIONS, N_BEAMS};

const RUN: u64 = 77;
static KEY: std::sync::LazyLock<AuthKey> = std::sync::LazyLock::new(|| AuthKey::new([9; 32]));
type SmallAgent<'a> = Agent<&'a mut PolicyStorage<POLICY_BLOB_SMALL>, POLICY_BLOB_SMALL, 32>;

fn cfg(driver: Driver) -> AgentConfig {
    AgentConfig {
        run_id: RUN,
        auth_key: Some(*KEY),
        driver,
        robot_id: 1,
        ..AgentConfig::default()
    }
}

fn frame(step: u32, x: f32, y: f32, yaw: f32) -> SensorFrame {
    SensorFrame {
        step,
        pose: Pose2 { x, y, yaw },
        ranges: [3.5; N_BEAMS],
        goal: (2.0, 0.0),
        collided: false,
        goal_reached: false,
        episode_start: step == 0,
    }
}

fn enc(m: &Message) -> Vec<u8> {
    common::encode(m, RUN, &KEY)
}

fn decode_all(out: &Outbox) -> Vec<Message> {
    out.to_cloud
        .iter()
        .chain(out.to_radio.iter())
        .map(|f| shared::decode(f, RUN, &KEY).unwrap().1)
        .collect()
}

/// A 29-48-5 policy that always prefers `favourite` (bias), as wire frames.
fn policy_frames(version: u32, favourite: usize, target: u16) -> Vec<Vec<u8>> {
    common::policy_frames(
        &common::favourite_blob(favourite),
        version,
        target,
        RUN,
        &KEY,
    )
}

#[test]
fn first_step_sends_forecast_second_sends_transition() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut a: SmallAgent = Agent::new(cfg(Driver::ScriptedGoToGoal), &mut st);
    let mut out = Outbox::new();
    let r = a.step(&frame(0, 0.0, 0.0, 0.0), &[], &mut out);
    assert_eq!(r.source, ActionSource::Scripted);
    assert_eq!(r.action, 2, "goal straight ahead");
    let msgs = decode_all(&out);
    assert!(msgs
        .iter()
        .any(|m| matches!(m, Message::PoseForecast(f) if f.robot == 1 && f.pred_x > 0.0)));
    assert!(!msgs.iter().any(|m| matches!(m, Message::Transition(_))));
    a.step(&frame(1, 0.0375, 0.0, 0.0), &[], &mut out);
    let t = decode_all(&out)
        .into_iter()
        .find_map(|m| {
            if let Message::Transition(t) = m {
                Some(t)
            } else {
                None
            }
        })
        .expect("transition of step 0");
    assert_eq!((t.step, t.action, t.robot), (0, 2, 1));
    assert!(t.reward > 0.0, "moved toward the goal: {}", t.reward);
    assert!(t.next_obs[25] < t.obs[25]);
}

#[test]
fn collision_marks_done_and_requests_update() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut a: SmallAgent = Agent::new(cfg(Driver::Advice), &mut st);
    let mut out = Outbox::new();
    a.step(&frame(0, 0.0, 0.0, 0.0), &[], &mut out);
    let mut f = frame(1, 0.03, 0.0, 0.0);
    f.collided = true;
    a.step(&f, &[], &mut out);
    let msgs = decode_all(&out);
    let t = msgs
        .iter()
        .find_map(|m| {
            if let Message::Transition(t) = m {
                Some(t.clone())
            } else {
                None
            }
        })
        .unwrap();
    assert_eq!(
        t.flags & (flags::DONE | flags::COLLISION),
        flags::DONE | flags::COLLISION
    );
    assert_eq!(t.reward, -1000.0);
    assert!(msgs.iter().any(
        |m| matches!(m, Message::UpdateRequest(u) if u.reason == shared::UpdateReason::Collision)
    ));
}

#[test]
fn policy_over_the_wire_drives_the_robot() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut c = cfg(Driver::Policy);
    c.explore.on = false;
    c.collision.on = false;
    let mut a: SmallAgent = Agent::new(c, &mut st);
    let mut out = Outbox::new();
    let r = a.step(&frame(0, 0.0, 0.0, 0.0), &[], &mut out);
    assert_eq!(r.source, ActionSource::NoPolicyAdvice);
    assert!(decode_all(&out).iter().any(
        |m| matches!(m, Message::UpdateRequest(u) if u.reason == shared::UpdateReason::Startup)
    ));
    // Policy for another robot: ignored.
    let other = policy_frames(1, 4, 3);
    let refs: Vec<&[u8]> = other.iter().map(|v| v.as_slice()).collect();
    let r = a.step(&frame(1, 0.0, 0.0, 0.0), &refs, &mut out);
    assert_eq!(r.policy_version, 0);
    assert_eq!(r.dropped.other_target as usize, other.len());
    // All chunks but one: still no policy.
    let mine = policy_frames(2, 4, ALL_ROBOTS);
    let partial: Vec<&[u8]> = mine[..mine.len() - 1]
        .iter()
        .map(|v| v.as_slice())
        .collect();
    assert_eq!(
        a.step(&frame(2, 0.0, 0.0, 0.0), &partial, &mut out)
            .policy_version,
        0
    );
    let last: Vec<&[u8]> = vec![mine.last().unwrap().as_slice()];
    let r = a.step(&frame(3, 0.0, 0.0, 0.0), &last, &mut out);
    assert!(r.policy_swapped);
    assert_eq!(
        (r.policy_version, r.source, r.action),
        (2, ActionSource::Policy, 4)
    );
    // An older policy favouring action 0 afterwards: stale, action stays 4.
    let old = policy_frames(1, 0, ALL_ROBOTS);
    let refs: Vec<&[u8]> = old.iter().map(|v| v.as_slice()).collect();
    let r = a.step(&frame(4, 0.0, 0.0, 0.0), &refs, &mut out);
    assert_eq!((r.policy_version, r.action), (2, 4));
    assert_eq!(r.dropped.stale_policy as usize, old.len());
    // A forged policy (wrong key) is dropped as bad auth.
    let mut forged = policy_frames(3, 0, ALL_ROBOTS);
    let last = forged[0].len() - 1;
    forged[0][last] ^= 1;
    let refs: Vec<&[u8]> = forged.iter().map(|v| v.as_slice()).collect();
    let r = a.step(&frame(5, 0.0, 0.0, 0.0), &refs, &mut out);
    assert_eq!(r.dropped.bad_auth, 1);
    assert_eq!(r.dropped.no_header as usize, forged.len() - 1);
    assert_eq!(r.policy_version, 2);
}

#[test]
fn neighbour_forecast_triggers_the_controller_for_the_yielding_robot() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut a: SmallAgent = Agent::new(cfg(Driver::ScriptedGoToGoal), &mut st);
    let mut out = Outbox::new();
    // Robot 0 (lower id, same tag) right ahead: robot 1 yields.
    let f0 = enc(&Message::PoseForecast(PoseForecast {
        robot: 0,
        step: 0,
        x: 0.5,
        y: 0.0,
        pred_x: 0.47,
        pred_y: 0.0,
        priority: true,
    }));
    let r = a.step(&frame(0, 0.0, 0.0, 0.0), &[&f0], &mut out);
    assert!(r.cc_triggered);
    assert_eq!(r.source, ActionSource::CollisionController);
    assert_ne!(r.action, 2);
    assert_eq!(a.neighbours().len(), 1);
}

#[test]
fn garbage_frames_are_counted_by_reason() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut a: SmallAgent = Agent::new(cfg(Driver::Advice), &mut st);
    let mut out = Outbox::new();
    let good = enc(&Message::PoseForecast(PoseForecast {
        robot: 0,
        step: 0,
        x: 3.0,
        y: 3.0,
        pred_x: 3.0,
        pred_y: 3.0,
        priority: true,
    }));
    let mut bad_tag = good.clone();
    bad_tag[HEADER_LEN] ^= 0xFF;
    let mut other_run = vec![0u8; MAX_FRAME];
    let n = shared::encode(
        &Message::PoseForecast(PoseForecast {
            robot: 0,
            step: 0,
            x: 0.0,
            y: 0.0,
            pred_x: 0.0,
            pred_y: 0.0,
            priority: true,
        }),
        RUN + 1,
        common::next_seq(),
        &KEY,
        &mut other_run,
    )
    .unwrap();
    other_run.truncate(n);
    let inbox: Vec<&[u8]> = vec![&[], &[1, 2, 3], &bad_tag, &other_run, &good];
    let r = a.step(&frame(0, 0.0, 0.0, 0.0), &inbox, &mut out);
    assert_eq!(r.dropped.truncated, 2);
    assert_eq!(r.dropped.bad_auth, 1);
    assert_eq!(r.dropped.wrong_run, 1);
    assert_eq!(r.dropped.total(), 4);
    assert_eq!(r.dropped.rejected(), 4);
    assert_eq!(a.neighbours().len(), 1);
}

/// A recorded frame sent again, an older frame of the same sender, and frames under another
/// key change nothing and are counted; each sender (neighbour robot, cloud kind) has its own
/// count, so one sender's numbers do not shadow another's.
#[test]
fn replayed_and_forged_frames_change_nothing_and_are_counted() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut a: SmallAgent = Agent::new(cfg(Driver::Policy), &mut st);
    let mut out = Outbox::new();
    let fc = |robot: u16, x: f32| {
        Message::PoseForecast(PoseForecast {
            robot,
            step: (x * 10.0) as u32,
            x,
            y: 3.0,
            pred_x: x,
            pred_y: 3.0,
            priority: true,
        })
    };
    let at = |seq: u64, m: &Message, key: &AuthKey| {
        let mut b = vec![0u8; MAX_FRAME];
        let n = shared::encode(m, RUN, seq, key, &mut b).unwrap();
        b.truncate(n);
        b
    };
    let held = |a: &SmallAgent| {
        a.neighbours()
            .iter()
            .map(|n| (n.robot, n.pos.0))
            .collect::<Vec<_>>()
    };
    let first = at(u64::MAX - 1, &fc(0, 3.0), &KEY);
    let r = a.step(&frame(0, 0.0, 0.0, 0.0), &[&first], &mut out);
    assert_eq!(r.dropped.total(), 0);
    assert_eq!(held(&a), vec![(0, 3.0)]);
    // The same bytes again, then robot 0 at lower numbers (0 included): replays.
    let older = at(0, &fc(0, 1.0), &KEY);
    let same = at(u64::MAX - 1, &fc(0, 1.5), &KEY);
    let r = a.step(&frame(1, 0.0, 0.0, 0.0), &[&first, &older, &same], &mut out);
    assert_eq!(r.dropped.replayed, 3);
    assert_eq!(r.dropped.rejected(), 3);
    assert_eq!(held(&a), vec![(0, 3.0)], "no replay moved the neighbour");
    // Robot 2 has its own count (0 is its first); robot 0 goes on above its last.
    let r2 = at(0, &fc(2, 4.0), &KEY);
    let next = at(u64::MAX, &fc(0, 3.5), &KEY);
    let r = a.step(&frame(2, 0.0, 0.0, 0.0), &[&r2, &next], &mut out);
    assert_eq!(r.dropped.total(), 0);
    assert_eq!(held(&a), vec![(0, 3.5), (2, 4.0)]);
    // Nothing is newer than u64::MAX.
    let r = a.step(
        &frame(3, 0.0, 0.0, 0.0),
        &[&at(u64::MAX, &fc(0, 9.0), &KEY)],
        &mut out,
    );
    assert_eq!(r.dropped.replayed, 1);
    // Forged: a fresh number under another key.
    let forged = at(1, &fc(5, 1.0), &AuthKey::new([1; 32]));
    let r = a.step(&frame(4, 0.0, 0.0, 0.0), &[&forged], &mut out);
    assert_eq!(r.dropped.bad_auth, 1);
    assert_eq!(a.neighbours().len(), 2);
    // A policy, then its recorded frames again (policy header and chunks): counted, no swap.
    let pol = policy_frames(3, 1, ALL_ROBOTS);
    let refs: Vec<&[u8]> = pol.iter().map(|v| v.as_slice()).collect();
    a.step(&frame(5, 0.0, 0.0, 0.0), &refs, &mut out);
    assert_eq!(a.policy_version(), 3);
    let r = a.step(&frame(6, 0.0, 0.0, 0.0), &refs, &mut out);
    assert_eq!(r.dropped.replayed as usize, pol.len());
    assert_eq!(a.policy_version(), 3);
    assert_eq!(a.dropped_total().replayed as usize, 3 + 1 + pol.len());
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(0.0f32),
        -10.0f32..10.0,
        any::<f32>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
    #[test]
    fn step_never_panics(
        inbox in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..200), 0..6),
        mutate in proptest::collection::vec((0usize..2000, any::<u8>()), 0..4),
        vals in proptest::collection::vec(any_f32(), 30),
        bools in proptest::collection::vec(any::<bool>(), 3),
        step in any::<u32>(),
        driver in 0u8..3,
    ) {
        let d = [Driver::Policy, Driver::Advice, Driver::ScriptedGoToGoal][driver as usize];
        let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
        let mut a: SmallAgent = Agent::new(cfg(d), &mut st);
        let mut out = Outbox::new();
        // A valid policy so the actor path runs too, then corrupted valid frames and random bytes.
        let pol = policy_frames(1, 2, ALL_ROBOTS);
        let refs: Vec<&[u8]> = pol.iter().map(|v| v.as_slice()).collect();
        a.step(&frame(0, 0.0, 0.0, 0.0), &refs, &mut out);
        let mut frames: Vec<Vec<u8>> = inbox.clone();
        let mut f = enc(&Message::PoseForecast(PoseForecast { robot: 2, step: 1, x: 0.2, y: 0.0, pred_x: 0.2, pred_y: 0.0, priority: false }));
        for (i, b) in &mutate {
            let n = f.len();
            f[i % n] = *b;
        }
        frames.push(f);
        let refs: Vec<&[u8]> = frames.iter().map(|v| v.as_slice()).collect();
        let mut ranges = [0f32; N_BEAMS];
        ranges.copy_from_slice(&vals[..N_BEAMS]);
        let sf = SensorFrame {
            step,
            pose: Pose2 { x: vals[24], y: vals[25], yaw: vals[26] },
            ranges,
            goal: (vals[27], vals[28]),
            collided: bools[0],
            goal_reached: bools[1],
            episode_start: bools[2],
        };
        for _ in 0..3 {
            let r = a.step(&sf, &refs, &mut out);
            prop_assert!((r.action as usize) < N_ACTIONS);
            prop_assert!(r.prev_reward.is_none_or(|v| v.is_finite()));
        }
    }
}

#[test]
fn owning_storage_works_and_config_round_trips_through_serde() {
    let storage: Box<PolicyStorage> = Box::default();
    let mut a: Agent<Box<PolicyStorage>> = Agent::new(cfg(Driver::ScriptedGoToGoal), storage);
    let mut out = Outbox::new();
    assert!((a.step(&frame(0, 0.0, 0.0, 0.0), &[], &mut out).action as usize) < N_ACTIONS);
    let agents: Vec<Agent<Box<PolicyStorage>>> = (0..2)
        .map(|_| Agent::new(AgentConfig::default(), Box::default()))
        .collect();
    assert_eq!(agents.len(), 2);
}

#[test]
fn config_serde_defaults_and_rejects_unknown_fields() {
    let c: AgentConfig = serde_json::from_str(
        r#"{"robot_id": 3, "driver": "Advice", "reward": {"advice_bonus": true}}"#,
    )
    .unwrap();
    assert_eq!(
        (c.robot_id, c.driver, c.reward.advice_bonus),
        (3, Driver::Advice, true)
    );
    assert_eq!(c.collision.safe_distance, 0.8);
    assert!(serde_json::from_str::<AgentConfig>(r#"{"robot_idd": 3}"#).is_err());
    let back: AgentConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
    // The parts are nested objects with their own defaults and unknown-field checks.
    let c: AgentConfig =
        serde_json::from_str(r#"{"shield": {"on": true}, "explore": {"with": "Random"}}"#).unwrap();
    assert!(c.shield.on && c.shield.rotate && c.explore.on);
    assert_eq!(c.explore.with, agent_core::ExploreWith::Random);
    assert!(serde_json::from_str::<AgentConfig>(r#"{"shield": {"marginm": 0.1}}"#).is_err());
    assert!(serde_json::from_str::<AgentConfig>(r#"{"shield_map": false}"#).is_err());
    // Every part's DEFAULT is its Default and the whole config's part, in const context.
    const C: AgentConfig = AgentConfig::DEFAULT;
    assert_eq!(C, AgentConfig::default());
    assert_eq!(C.world, agent_core::WorldConfig::default());
    assert_eq!(C.advice, agent_core::AdviceConfig::default());
    assert_eq!(C.collision, agent_core::CollisionConfig::default());
    assert_eq!(C.shield, agent_core::ShieldConfig::default());
}

/// A forecast of a robot the full neighbour table would not take (farther than all eight kept) is
/// dropped before its tag is computed and counted as the authentic frame would be; it leaves the
/// replay state as it was, as if it had been lost on the radio.
#[test]
fn a_far_forecast_the_full_table_refuses_is_dropped_unchecked() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut a: SmallAgent = Agent::new(cfg(Driver::Advice), &mut st);
    let mut out = Outbox::new();
    let at = |seq: u64, robot: u16, x: f32, step: u32, key: &AuthKey| {
        let m = Message::PoseForecast(PoseForecast {
            robot,
            step,
            x,
            y: 3.0,
            pred_x: x,
            pred_y: 3.0,
            priority: true,
        });
        let mut b = vec![0u8; MAX_FRAME];
        let n = shared::encode(&m, RUN, seq, key, &mut b).unwrap();
        b.truncate(n);
        b
    };
    let held = |a: &SmallAgent| {
        let mut v: Vec<u16> = a.neighbours().iter().map(|n| n.robot).collect();
        v.sort_unstable();
        v
    };
    let here = |step: u32| frame(step, 0.0, 3.0, 0.0);
    // Seven near robots and robot 30 far fill the table; robot 17 (near) then pushes 30 out.
    let mut first: Vec<Vec<u8>> = (10..17u16)
        .map(|r| at(1, r, 0.1 * f32::from(r - 9), 0, &KEY))
        .collect();
    first.push(at(100, 30, 3.0, 0, &KEY));
    let inbox: Vec<&[u8]> = first.iter().map(|f| f.as_slice()).collect();
    assert_eq!(a.step(&here(0), &inbox, &mut out).dropped.total(), 0);
    let near17 = at(1, 17, 0.8, 0, &KEY);
    assert_eq!(a.step(&here(1), &[&near17], &mut out).dropped.total(), 0);
    assert_eq!(held(&a), (10..18).collect::<Vec<u16>>());
    // Robot 30 far again: an older number is a replay, a newer one is refused by the full table
    // (stale), a forged one is refused the same way, unchecked (not `bad_auth`).
    let old = at(50, 30, 3.0, 1, &KEY);
    let newer = at(150, 30, 3.0, 2, &KEY);
    let forged = at(7, 31, 3.0, 2, &AuthKey::new([1; 32]));
    let keep: Vec<Vec<u8>> = (10..18u16)
        .map(|r| at(2, r, 0.1 * f32::from(r - 9), 1, &KEY))
        .collect();
    let mut inbox: Vec<&[u8]> = keep.iter().map(|f| f.as_slice()).collect();
    inbox.extend([old.as_slice(), newer.as_slice(), forged.as_slice()]);
    let r = a.step(&here(2), &inbox, &mut out);
    assert_eq!(
        (
            r.dropped.replayed,
            r.dropped.stale_forecast,
            r.dropped.bad_auth
        ),
        (1, 2, 0)
    );
    assert_eq!(r.dropped.total(), 3);
    assert_eq!(held(&a), (10..18).collect::<Vec<u16>>());
    // Robot 30 comes near with a number between the last taken (100) and the refused one (150):
    // taken, as it would be had the refused frame been lost.
    let near30 = at(120, 30, 0.05, 3, &KEY);
    let r = a.step(&here(3), &[&near30], &mut out);
    assert_eq!(r.dropped.total(), 0);
    assert!(held(&a).contains(&30));
}

/// The inbox's forecasts against the plain order of checks (every tag, then the replay state,
/// then the table) on random crowds with increasing numbers and forged frames: the same table
/// after every step, the same counters (a forged frame may be counted as refused instead of
/// `bad_auth`). Fewer senders than the replay state's slots (`MAX_RADIO_PEERS`): beyond that, which
/// robots get one depends on which frames were taken.
#[test]
fn forecasts_fill_the_table_as_the_plain_order_of_checks_does() {
    use agent_core::inbox_seqs::InboxSeqs;
    use agent_core::neighbours::{Heard, Neighbours};
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let c = cfg(Driver::Advice);
    let timeout = c.collision.neighbour_timeout_steps;
    let mut a: SmallAgent = Agent::new(c, &mut st);
    let mut out = Outbox::new();
    let (mut nb, mut seqs) = (Neighbours::new(), InboxSeqs::new());
    let forger = AuthKey::new([3; 32]);
    let mut s = 0x9e37_79b9u32;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        s
    };
    let mut seq = [0u64; 30];
    let (mut refused, mut forged_unchecked) = (0, 0);
    for step in 0..300u32 {
        let pose = frame(step, (step % 50) as f32 * 0.1, 1.0, 0.0);
        let mut frames = Vec::new();
        for _ in 0..(rnd() % 20) {
            let robot = (rnd() % 30) as u16;
            let f = PoseForecast {
                robot,
                step: step + rnd() % 3,
                x: (rnd() % 100) as f32 * 0.07,
                y: (rnd() % 100) as f32 * 0.05,
                pred_x: 1.0,
                pred_y: 2.0,
                priority: rnd() % 2 == 0,
            };
            let forged = rnd() % 8 == 0;
            let i = robot as usize;
            seq[i] += 1 + u64::from(rnd() % 3);
            let mut b = vec![0u8; MAX_FRAME];
            let key = if forged { &forger } else { &*KEY };
            let n = shared::encode(&Message::PoseForecast(f), RUN, seq[i], key, &mut b).unwrap();
            b.truncate(n);
            frames.push(b);
        }
        let inbox: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        let r = a.step(&pose, &inbox, &mut out);
        let (mut stale, mut replayed, mut bad_auth) = (0u32, 0u32, 0u32);
        for b in &inbox {
            match shared::envelope::decode_forecast(b, RUN, &KEY) {
                Ok((h, f)) if seqs.fresh_forecast(&h, &f) => {
                    match nb.hear(&f, 1, step, (pose.pose.x, pose.pose.y)) {
                        Heard::Updated { .. } => {}
                        Heard::Ignored | Heard::Full => stale += 1,
                    }
                }
                Ok(_) => replayed += 1,
                Err(_) => bad_auth += 1,
            }
        }
        nb.expire(step, timeout);
        let table = |n: &Neighbours| {
            let mut v: Vec<_> = n
                .iter()
                .map(|e| (e.robot, e.their_step, e.heard_at))
                .collect();
            v.sort_unstable();
            v
        };
        assert_eq!(table(a.neighbours()), table(&nb), "step {step}");
        let d = r.dropped;
        assert_eq!(
            d.replayed + d.stale_forecast + d.bad_auth,
            replayed + stale + bad_auth
        );
        assert!(
            d.bad_auth <= bad_auth && d.replayed == replayed,
            "step {step}"
        );
        refused += d.stale_forecast;
        forged_unchecked += bad_auth - d.bad_auth;
    }
    assert!(
        refused > 100 && forged_unchecked > 10,
        "{refused} {forged_unchecked}"
    );
}

/// Advice when stuck (`AdviceConfig::stuck_steps`): a robot whose policy makes no progress executes
/// a^j in tests, never in training.
#[test]
fn a_stuck_policy_gives_way_to_advice_in_tests_only() {
    // `neighbour_m`: a neighbour heard every step this far behind the robot (none: no neighbour).
    let run = |eval: bool, crowd_m: f32, neighbour_m: Option<f32>| -> Vec<ActionSource> {
        let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
        let mut c = cfg(Driver::Policy);
        c.explore.on = false;
        c.collision.on = false;
        c.eval = eval;
        c.advice.stuck_steps = 5;
        c.advice.stuck_crowd_m = crowd_m;
        let mut a: SmallAgent = Agent::new(c, &mut st);
        let mut out = Outbox::new();
        let policy = policy_frames(1, 4, ALL_ROBOTS);
        // The pose never changes: no progress toward the goal 2 m ahead.
        (0..14)
            .map(|k| {
                let mut inbox: Vec<Vec<u8>> = if k == 0 { policy.clone() } else { Vec::new() };
                if let Some(d) = neighbour_m {
                    inbox.push(enc(&Message::PoseForecast(PoseForecast {
                        robot: 0,
                        step: k,
                        x: -d,
                        y: 0.0,
                        pred_x: -d,
                        pred_y: 0.0,
                        priority: true,
                    })));
                }
                let refs: Vec<&[u8]> = inbox.iter().map(|v| v.as_slice()).collect();
                a.step(&frame(k, 0.0, 0.0, 0.0), &refs, &mut out).source
            })
            .collect()
    };
    use ActionSource::{Policy, StuckAdvice};
    let tested = run(true, 0.0, None);
    // Steps 0-3 count, the fifth step without progress (4) starts five steps of advice (4-8),
    // then 9-12 count again and 13 starts advice again.
    assert_eq!(&tested[..4], [Policy; 4]);
    assert_eq!(&tested[4..9], [StuckAdvice; 5]);
    assert_eq!(&tested[9..13], [Policy; 4]);
    assert_eq!(tested[13], StuckAdvice);
    assert!(run(false, 0.0, None).iter().all(|s| *s == Policy));
    // A neighbour 1 m away: its steps do not count within 1.5 m, and do beyond 0.8 m.
    assert!(run(true, 1.5, Some(1.0)).iter().all(|s| *s == Policy));
    assert_eq!(run(true, 0.8, Some(1.0)), tested);
    assert_eq!(run(true, 0.0, Some(1.0)), tested);
}

/// A crowd of 64, the largest the crowd scenarios test: the robot drives past a line of the 63
/// others, hearing every one each step, so the nearest ones change as it goes. Every sender it
/// has ever kept keeps its replay slot; the last ones it meets (the highest ids) are still heard.
#[test]
fn in_a_crowd_of_64_the_nearest_robots_are_heard_whatever_their_ids() {
    let mut st = PolicyStorage::<POLICY_BLOB_SMALL>::new();
    let mut a: SmallAgent = Agent::new(cfg(Driver::Advice), &mut st);
    let mut out = Outbox::new();
    for step in 0..64u32 {
        let frames: Vec<Vec<u8>> = (0..64u16)
            .filter(|&r| r != 1)
            .map(|robot| {
                let (x, y) = (robot as f32, 1.0);
                enc(&Message::PoseForecast(PoseForecast {
                    robot,
                    step,
                    x,
                    y,
                    pred_x: x,
                    pred_y: y,
                    priority: false,
                }))
            })
            .collect();
        let inbox: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        let r = a.step(&frame(step, step as f32, 0.0, 0.0), &inbox, &mut out);
        assert_eq!(r.dropped.replayed, 0, "step {step}: a sender was refused");
    }
    let heard: Vec<u16> = a.neighbours().iter().map(|n| n.robot).collect();
    assert!(
        heard.contains(&63) && heard.contains(&62),
        "the nearest robots are not heard: {heard:?}"
    );
}
