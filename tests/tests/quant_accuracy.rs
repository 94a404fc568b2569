//! Quantisation accuracy: observations recorded in the sim (two robots driven by
//! self-advice in Env1), a float actor 29-512-512-5 in tch, its blob from
//! `shared::quant::quantize_with_scratch` (calibrated on every 5th observation, error-compensating
//! rounding), and the robot's integer
//! path (`agent_core::mlp`). Argmax agreement with the float actor must be >= 99.5 %; the largest
//! output error is printed (and recorded in docs/quantisation.md). Every forward pass is also
//! checked bit for bit against the portable reference `shared::quant::forward_fixed` (the robot's
//! `Mlp` runs the AVX2 kernel on hosts that have it).
//!
//! Two actors: a random-initialised one (PyTorch's default Linear init, seeded: five logits close
//! together, the hardest case for argmax agreement) and a briefly trained one (behaviour cloning of
//! the self-advice action with Adam, a few hundred updates: the margins of a real policy).

use agent_core::mlp::Mlp;
use agent_core::observation::to_fixed;
use agent_core::{AgentConfig, Driver, ExploreConfig};
use shared::quant::{
    blob_len, forward_fixed, quantize_with_scratch, scratch_len, BlobView, FloatLayer,
};
use shared::{LayerShape, Message, OBS_DIM};
use sim_host::{Sim, SimConfig};
use std::sync::OnceLock;
use tch::{nn, nn::Module, nn::OptimizerConfig, Device, Kind, Tensor};

/// Observations and the self-advice action taken there.
struct Recording {
    obs: Vec<[f32; OBS_DIM]>,
    advised: Vec<u8>,
}

fn recording() -> &'static Recording {
    static REC: OnceLock<Recording> = OnceLock::new();
    REC.get_or_init(|| record_observations(10_000))
}

fn record_observations(min: usize) -> Recording {
    let map = sim_host::map::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../maps/env1.toml"))
        .expect("env1 map");
    let key = shared::AuthKey::new([0x11; 32]);
    let agent = AgentConfig {
        driver: Driver::Advice,
        auth_key: Some(key),
        explore: ExploreConfig::OFF,
        ..AgentConfig::default()
    };
    let mut sim = Sim::new(&map, &SimConfig::default(), &agent, 2, 7).expect("sim");
    let mut rec = Recording {
        obs: Vec::new(),
        advised: Vec::new(),
    };
    while rec.obs.len() < min {
        let out = sim.step::<&[u8]>(&[]);
        for f in out.to_cloud.iter() {
            if let Ok((_, Message::Transition(t))) = shared::decode(f, agent.run_id, &key) {
                rec.obs.push(t.obs);
                rec.advised.push(t.advised_action);
            }
        }
    }
    rec
}

fn weights(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.flatten(0, -1)).expect("f32 tensor")
}

/// tch's random generator is global: the tests take turns so that the seeded init and the
/// training batches do not depend on the other test's thread (reproducible numbers).
fn tch_lock() -> std::sync::MutexGuard<'static, ()> {
    static TCH: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TCH.lock().unwrap_or_else(|e| e.into_inner())
}

const DIMS: [i64; 4] = [OBS_DIM as i64, 512, 512, 5];

/// The actor 29-512-512-5 with PyTorch's default init from `seed`.
fn actor(seed: i64) -> (nn::VarStore, nn::Sequential) {
    tch::manual_seed(seed);
    let vs = nn::VarStore::new(Device::Cpu);
    let mut net = nn::seq();
    for i in 0..3 {
        net = net.add(nn::linear(
            vs.root() / format!("l{i}"),
            DIMS[i],
            DIMS[i + 1],
            Default::default(),
        ));
        if i < 2 {
            net = net.add_fn(|x| x.relu());
        }
    }
    (vs, net)
}

/// Behaviour cloning of the self-advice action: `updates` Adam steps (lr 1e-3) on batches of 256.
fn train(vs: &nn::VarStore, net: &nn::Sequential, rec: &Recording, updates: usize) -> f64 {
    let mut opt = nn::Adam::default().build(vs, 1e-3).expect("adam");
    let flat: Vec<f32> = rec.obs.iter().flat_map(|o| o.iter().copied()).collect();
    let x = Tensor::from_slice(&flat).view([rec.obs.len() as i64, OBS_DIM as i64]);
    let y = Tensor::from_slice(&rec.advised.iter().map(|a| *a as i64).collect::<Vec<_>>());
    let mut loss_v = 0.0;
    for _ in 0..updates {
        let idx = Tensor::randint(rec.obs.len() as i64, [256], (Kind::Int64, Device::Cpu));
        let loss = net
            .forward(&x.index_select(0, &idx))
            .cross_entropy_for_logits(&y.index_select(0, &idx));
        opt.backward_step(&loss);
        loss_v = loss.double_value(&[]);
    }
    loss_v
}

struct Accuracy {
    n: usize,
    agree: usize,
    max_err: f32,
    mean_err: f64,
    max_logit: f32,
    /// Agreement on the observations not used for calibration (4 of every 5).
    held_out: usize,
    n_held_out: usize,
    /// Largest float top-2 margin among the observations whose argmax differs.
    max_flipped_margin: f32,
}

/// Quantises `vs`'s actor and compares the robot's integer path with the float actor on the first
/// `n` recorded observations.
fn measure(
    label: &str,
    vs: &nn::VarStore,
    net: &nn::Sequential,
    rec: &Recording,
    n: usize,
) -> Accuracy {
    let obs = &rec.obs[..n];
    let vars = vs.variables();
    let ws: Vec<(Vec<f32>, Vec<f32>)> = (0..3)
        .map(|i| {
            (
                weights(&vars[&format!("l{i}.weight")]),
                weights(&vars[&format!("l{i}.bias")]),
            )
        })
        .collect();
    let layers: Vec<FloatLayer> = (0..3)
        .map(|i| FloatLayer {
            inputs: DIMS[i] as usize,
            outputs: DIMS[i + 1] as usize,
            weights: &ws[i].0,
            bias: &ws[i].1,
        })
        .collect();
    let shapes: Vec<LayerShape> = DIMS
        .windows(2)
        .map(|d| LayerShape {
            inputs: d[0] as u16,
            outputs: d[1] as u16,
        })
        .collect();
    let mut blob = vec![0u8; blob_len(&shapes)];
    let calib: Vec<[f32; OBS_DIM]> = obs.iter().step_by(5).copied().collect();
    let mut scratch = vec![0f64; scratch_len(512)];
    let t0 = std::time::Instant::now();
    let info = quantize_with_scratch(&layers, &calib, &mut blob, &mut scratch).expect("quantise");
    eprintln!(
        "{label}: quantised with {} calibration observations in {:.2} s",
        calib.len(),
        t0.elapsed().as_secs_f64()
    );
    let view = BlobView::parse(&blob).expect("blob parses");

    let flat: Vec<f32> = obs.iter().flat_map(|o| o.iter().copied()).collect();
    let x = Tensor::from_slice(&flat).view([n as i64, OBS_DIM as i64]);
    let float_logits: Vec<f32> = tch::no_grad(|| weights(&net.forward(&x).to_kind(Kind::Float)));
    let mut mlp = Mlp::new();
    let mut ref_scratch = vec![0i32; 2 * 512 + shared::quant::MAX_INPUTS];
    let mut acc = Accuracy {
        n,
        agree: 0,
        max_err: 0.0,
        mean_err: 0.0,
        max_logit: 0.0,
        max_flipped_margin: 0.0,
        held_out: 0,
        n_held_out: 0,
    };
    for (k, o) in obs.iter().enumerate() {
        let mut xq = [0i16; OBS_DIM];
        to_fixed(o, view.input_shift(), &mut xq);
        let (a, q) = mlp.act(&view, &xq).expect("forward");
        // the robot's kernel (AVX2 where the CPU has it) against the portable reference, same bits
        assert_eq!(
            q,
            forward_fixed(&blob, o, &mut ref_scratch).expect("reference forward"),
            "observation {k}: robot kernel and reference differ"
        );
        let f = &float_logits[k * 5..k * 5 + 5];
        let fa = (0..5).fold(0, |b, i| if f[i] > f[b] { i } else { b });
        if k % 5 != 0 {
            acc.n_held_out += 1;
            acc.held_out += (a as usize == fa) as usize;
        }
        if a as usize == fa {
            acc.agree += 1;
        } else {
            acc.max_flipped_margin = acc.max_flipped_margin.max(f[fa] - f[a as usize]);
        }
        for i in 0..5 {
            let e = (q[i] as f32 * info.logit_scale() - f[i]).abs();
            acc.max_err = acc.max_err.max(e);
            acc.mean_err += e as f64 / (5 * n) as f64;
            acc.max_logit = acc.max_logit.max(f[i].abs());
        }
    }
    eprintln!(
        "quant accuracy, {label}: {} observations, argmax agreement {:.3} % ({}; not calibrated on: {:.3} %), largest |logit error| {:.5} (mean {:.6}), largest |logit| {:.4}, largest top-2 margin flipped {:.5}, input_shift {}",
        acc.n,
        100.0 * acc.agree as f64 / acc.n as f64,
        acc.agree,
        100.0 * acc.held_out as f64 / acc.n_held_out as f64,
        acc.max_err,
        acc.mean_err,
        acc.max_logit,
        acc.max_flipped_margin,
        info.input_shift
    );
    acc
}

fn check(acc: &Accuracy) {
    let rate = acc.agree as f64 / acc.n as f64;
    assert!(
        rate >= 0.995,
        "argmax agreement {:.3} % < 99.5 %",
        100.0 * rate
    );
    let rate = acc.held_out as f64 / acc.n_held_out as f64;
    assert!(
        rate >= 0.995,
        "argmax agreement on observations not calibrated on {:.3} % < 99.5 %",
        100.0 * rate
    );
}

#[test]
fn random_actor_agrees_on_10000_sim_observations() {
    let _tch = tch_lock();
    // the seed of the docs' table, and a second one (more seeds: docs/quantisation.md)
    for seed in RANDOM_SEEDS {
        let (vs, net) = actor(seed);
        let acc = measure(
            &format!("random actor, seed {seed}"),
            &vs,
            &net,
            recording(),
            10_000,
        );
        check(&acc);
    }
}

const RANDOM_SEEDS: [i64; 2] = [20_240_601, 3];

#[test]
fn trained_actor_agrees_on_10000_sim_observations() {
    let _tch = tch_lock();
    let rec = recording();
    let (vs, net) = actor(7);
    let loss = train(&vs, &net, rec, 300);
    let label = format!("trained actor (300 BC updates, loss {loss:.3})");
    let acc = measure(&label, &vs, &net, rec, 10_000);
    check(&acc);
}
