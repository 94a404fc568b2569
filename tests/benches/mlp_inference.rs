//! ns per inference and per MAC of the fixed-point actor (agent-core's integer path) for the
//! paper's 29-512-512-5, beside the same network's f32 forward in tch at batch 1.
//!
//! cargo bench -p e2e-tests --bench mlp_inference   (tch finds libtorch through .cargo/config.toml)

use agent_core::mlp::Mlp;
use agent_core::observation::to_fixed;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use e2e_tests::actor::{float_layers, random_actor};
use shared::quant::{
    blob_len, forward_q, quantize_into, quantize_with_scratch, requantize, scratch_len, BlobView,
    LayerView, ACT_MAX, ROW_BYTES,
};
use shared::{LayerShape, OBS_DIM};
use std::hint::black_box;
use tch::{Kind, Tensor};

fn obs(k: usize) -> [f32; OBS_DIM] {
    core::array::from_fn(|i| {
        (((i * 7919 + k * 104_729) % 1000) as f32 / 1000.0) * if i == 25 { 2.0 } else { 1.0 }
            - if i >= 27 { 0.5 } else { 0.0 }
    })
}

/// The kernel as it was before the 16-lane rewrite (a plain zip loop), same arithmetic: the
/// baseline row of docs/agent-core.md's Speed table, measured in the same run.
fn old_layer(layer: &LayerView<'_>, x: &[i16], out: &mut [i32]) {
    for (r, (o, rec)) in out
        .iter_mut()
        .zip(layer.rows.chunks_exact(ROW_BYTES))
        .enumerate()
    {
        let w = &layer.weights[r * layer.inputs..(r + 1) * layer.inputs];
        let mut s = 0i32;
        for (a, b) in w.iter().zip(x.iter()) {
            s = s.wrapping_add((*a as i8 as i16 as i32).wrapping_mul(*b as i32));
        }
        let rd = |k: usize| i32::from_le_bytes([rec[k], rec[k + 1], rec[k + 2], rec[k + 3]]);
        let y = requantize(rd(0).wrapping_add(s), rd(4), rd(8) as u32);
        *o = if layer.last {
            y.clamp(i32::MIN as i64, i32::MAX as i64) as i32
        } else {
            y.clamp(0, ACT_MAX as i64) as i32
        };
    }
}

fn old_forward(view: &BlobView<'_>, x: &[i16], a: &mut [i16; 512], b: &mut [i16; 512]) -> [i32; 5] {
    let mut tmp = [0i32; 512];
    let mut logits = [0i32; 5];
    let (l0, l1, l2) = (
        view.layer(0).unwrap(),
        view.layer(1).unwrap(),
        view.layer(2).unwrap(),
    );
    old_layer(&l0, x, &mut tmp[..l0.outputs]);
    a.iter_mut()
        .zip(tmp.iter())
        .for_each(|(d, s)| *d = *s as i16);
    old_layer(&l1, &a[..], &mut tmp[..l1.outputs]);
    b.iter_mut()
        .zip(tmp.iter())
        .for_each(|(d, s)| *d = *s as i16);
    old_layer(&l2, &b[..], &mut logits);
    logits
}

fn bench(c: &mut Criterion) {
    let dims = [OBS_DIM, 512, 512, 5];
    let actor = random_actor(&dims, 1);
    let layers = float_layers(&actor);
    let shapes: Vec<LayerShape> = dims
        .windows(2)
        .map(|d| LayerShape {
            inputs: d[0] as u16,
            outputs: d[1] as u16,
        })
        .collect();
    let mut blob = vec![0u8; blob_len(&shapes)];
    let calib: Vec<[f32; OBS_DIM]> = (0..256).map(obs).collect();
    // The quantiser's cost in this (release) build, once each: nearest rounding, and the
    // error-compensating rounding the trainer should use (docs/quantisation.md).
    let mut scratch = vec![0f64; scratch_len(512)];
    for n_cal in [64usize, 256] {
        let t = std::time::Instant::now();
        quantize_into(&layers, &calib[..n_cal], &mut blob).expect("quantise");
        let near = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        quantize_with_scratch(&layers, &calib[..n_cal], &mut blob, &mut scratch).expect("quantise");
        println!(
            "quantiser, 29-512-512-5, {n_cal} calibration observations: quantize_into {near:.3} s, quantize_with_scratch {:.3} s",
            t.elapsed().as_secs_f64()
        );
    }
    quantize_into(&layers, &calib, &mut blob).expect("quantise");
    let view = BlobView::parse(&blob).expect("blob");
    let macs = view.macs() as u64;
    let mut mlp = Mlp::new();
    let inputs: Vec<[i16; OBS_DIM]> = (0..64)
        .map(|k| {
            let mut x = [0i16; OBS_DIM];
            to_fixed(&obs(k), view.input_shift(), &mut x);
            x
        })
        .collect();

    let mut g = c.benchmark_group("actor_29_512_512_5");
    g.throughput(Throughput::Elements(macs));
    let mut k = 0usize;
    g.bench_function("fixed_point_agent_core", |b| {
        b.iter(|| {
            k = (k + 1) % inputs.len();
            black_box(mlp.act(&view, black_box(&inputs[k])))
        })
    });

    // the portable kernel (what a CPU without AVX2 runs; the SSE2 baseline)
    let (mut pa, mut pb) = ([0i16; 512], [0i16; 512]);
    for x in &inputs {
        assert_eq!(
            forward_q(&view, x, &mut pa, &mut pb).unwrap(),
            mlp.act(&view, x).unwrap().1,
            "portable and dispatched kernels differ"
        );
    }
    let mut k = 0usize;
    g.bench_function("fixed_point_portable_sse2", |bch| {
        bch.iter(|| {
            k = (k + 1) % inputs.len();
            black_box(forward_q(&view, black_box(&inputs[k]), &mut pa, &mut pb))
        })
    });

    let (mut a, mut b) = ([0i16; 512], [0i16; 512]);
    for x in &inputs {
        assert_eq!(
            old_forward(&view, x, &mut a, &mut b),
            mlp.act(&view, x).unwrap().1,
            "old and new kernels differ"
        );
    }
    let mut k = 0usize;
    g.bench_function("fixed_point_old_zip_kernel", |bch| {
        bch.iter(|| {
            k = (k + 1) % inputs.len();
            black_box(old_forward(&view, black_box(&inputs[k]), &mut a, &mut b))
        })
    });

    let _guard = tch::no_grad_guard();
    let ws: Vec<(Tensor, Tensor)> = actor
        .iter()
        .map(|l| {
            (
                Tensor::from_slice(&l.weights).view([l.outputs as i64, l.inputs as i64]),
                Tensor::from_slice(&l.bias),
            )
        })
        .collect();
    let xs: Vec<Tensor> = (0..64)
        .map(|k| Tensor::from_slice(&obs(k)).view([1, OBS_DIM as i64]))
        .collect();
    let fwd = |x: &Tensor| {
        let mut a = x.shallow_clone();
        for (i, (w, b)) in ws.iter().enumerate() {
            a = a.linear(w, Some(b));
            if i + 1 < ws.len() {
                a = a.relu();
            }
        }
        a
    };
    for threads in [1, 0] {
        if threads == 1 {
            tch::set_num_threads(1);
        } else {
            tch::set_num_threads(
                std::thread::available_parallelism()
                    .map(|n| n.get() as i32)
                    .unwrap_or(1),
            );
        }
        let name = if threads == 1 {
            "tch_f32_batch1_1thread".to_string()
        } else {
            format!("tch_f32_batch1_{}threads", tch::get_num_threads())
        };
        let mut k = 0usize;
        g.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % xs.len();
                let y = fwd(black_box(&xs[k]));
                black_box(y.argmax(-1, false).int64_value(&[0]))
            })
        });
    }
    let _ = Kind::Float;
    g.finish();
    println!(
        "MACs per inference: {macs}; agent-core kernel: {}",
        if agent_core::mlp::avx2::available() {
            "AVX2 (run-time dispatch)"
        } else {
            "portable (no AVX2)"
        }
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
