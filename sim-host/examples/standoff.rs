//! What the waiting robots of a crowd scenario do (debugging aid for stand-offs): the shielded
//! advisor on one scenario; per robot, the steps it made no progress toward its goal, and in them
//! who chose the executed action, whether the collision controller triggered, and which actions ran.
//!
//! `cargo run --release -p sim-host --example standoff -- [KIND] [ROBOTS] [STEPS] [off]`
//! (`off`: the crowd rules of Phase 3 off, docs/agent-core.md "Stand-offs in crowds"; else the
//! defaults). Env: `SNAP=K` prints every robot's pose, goal, tag and action source every K steps;
//! `RULES=closing,yielded,standoff=T,safe=D,unstick=T` turns crowd switches on.
use agent_core::{
    ActionSource, AgentConfig, CollisionConfig, Driver, ExploreConfig, ShieldConfig, YieldFrom,
};
use sim_host::scenario::{self, Kind};
use sim_host::{EventKind, Sim, SimConfig};
use std::path::Path;
use std::sync::{Arc, Mutex};

#[derive(Clone, Copy, Default)]
struct Rec {
    x: f32,
    y: f32,
    gx: f32,
    gy: f32,
    source: u8,
    action: u8,
    cc: bool,
    tag: bool,
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind: Kind = args
        .get(1)
        .map(|s| s.parse().expect("kind"))
        .unwrap_or(Kind::Doorway);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(16);
    let steps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1200);
    let mut agent = AgentConfig {
        driver: Driver::Advice,
        auth_key: Some(sim_host::standalone_key()),
        explore: ExploreConfig::OFF,
        shield: ShieldConfig {
            on: true,
            ..ShieldConfig::DEFAULT
        },
        ..AgentConfig::default()
    };
    if args.get(4).map(String::as_str) == Some("off") {
        agent.collision = CollisionConfig {
            closing_only: false,
            yield_from: YieldFrom::All,
            standoff_steps: 0,
            ..agent.collision
        };
    }
    for r in std::env::var("RULES").unwrap_or_default().split(',') {
        let mut c = agent.collision;
        match r.split_once('=') {
            _ if r == "closing" => c.closing_only = true,
            _ if r == "yielded" => c.yield_from = YieldFrom::Yielded,
            Some(("standoff", t)) => c.standoff_steps = t.parse().expect("standoff=STEPS"),
            Some(("safe", d)) => c.safe_distance = d.parse().expect("safe=METRES"),
            Some(("unstick", t)) => agent.shield.unstick_steps = t.parse().expect("unstick=STEPS"),
            _ if r.is_empty() => {}
            _ => {
                panic!("RULES: {r:?}: accepted are closing, yielded, standoff=T, safe=D, unstick=T")
            }
        }
        agent.collision = c;
    }
    let text = scenario::generate(kind, n, 1).expect("scenario");
    let map = sim_host::map::toml_format::parse(Path::new("s.toml"), &text).expect("loads");
    let cfg = SimConfig::default();
    let mut sim = Sim::new(&map, &cfg, &agent, n, 1).expect("sim");
    let log: Arc<Mutex<Vec<Vec<Rec>>>> = Arc::new(Mutex::new(vec![Vec::new(); n]));
    let l2 = log.clone();
    sim.set_recorder(Box::new(move |r| {
        let src = match r.result.source {
            ActionSource::Advice => 0,
            ActionSource::CollisionController => 1,
            ActionSource::Shield => 2,
            _ => 3,
        };
        l2.lock().unwrap()[r.robot as usize].push(Rec {
            x: r.frame.pose.x,
            y: r.frame.pose.y,
            gx: r.frame.goal.0,
            gy: r.frame.goal.1,
            source: src,
            action: r.result.action,
            cc: r.result.cc_triggered,
            tag: false,
        });
    }));
    let (mut goals, mut coll, mut timeouts) = (0, 0, 0);
    let snap: usize = std::env::var("SNAP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    for t in 0..steps {
        if snap > 0 && t % snap == 0 && t > 0 {
            let l = log.lock().unwrap();
            println!("-- step {t}");
            for (i, recs) in l.iter().enumerate() {
                let r = recs[recs.len() - 1];
                let yaw = sim.world().robots()[i].pose.yaw;
                println!(
                    "  {i:2} ({:5.2},{:5.2}) yaw {:5.2} goal ({:5.2},{:5.2}) tag {} src {} a {} cc {}",
                    r.x, r.y, yaw, r.gx, r.gy, r.tag as u8, r.source, r.action, r.cc as u8
                );
            }
        }
        let out = sim.step::<&[u8]>(&[]);
        for e in &out.events {
            match e.kind {
                EventKind::Goal => goals += 1,
                EventKind::Collision => coll += 1,
                EventKind::Timeout => timeouts += 1,
            }
        }
        let tags: Vec<bool> = sim.agents().iter().map(|a| a.priority()).collect();
        let mut l = log.lock().unwrap();
        for (i, t) in tags.iter().enumerate() {
            if let Some(r) = l[i].last_mut() {
                r.tag = *t;
            }
        }
    }
    println!(
        "{} {n}: goals {goals} collisions {coll} timeouts {timeouts}",
        kind.name()
    );
    let l = log.lock().unwrap();
    const W: usize = 20;
    for (i, recs) in l.iter().enumerate() {
        // Steps in 20-step windows with less than 0.1 m progress toward the goal.
        let (mut stuck, mut src, mut act, mut cc) = (0, [0usize; 4], [0usize; 7], 0);
        for w in recs.chunks(W) {
            let (a, b) = (w[0], w[w.len() - 1]);
            let d = |r: Rec| ((r.gx - r.x).powi(2) + (r.gy - r.y).powi(2)).sqrt();
            if a.gx == b.gx && a.gy == b.gy && d(a) - d(b) < 0.1 && d(b) > 0.3 {
                stuck += w.len();
                for r in w {
                    src[r.source as usize] += 1;
                    act[(r.action as usize).min(6)] += 1;
                    cc += r.cc as usize;
                }
            }
        }
        let last = recs[recs.len() - 1];
        println!(
            "robot {i:2}: stuck {stuck:4} steps: advice {} cc {} shield {} other {} | cc triggered {cc} | actions {act:?} | end ({:.2}, {:.2}) goal ({:.2}, {:.2}) tag {}",
            src[0], src[1], src[2], src[3], last.x, last.y, last.gx, last.gy, last.tag
        );
    }
}
