//! A float actor (the paper's 29-512-512-5, ReLU between layers) with PyTorch's default
//! initialisation, shared by the quantisation accuracy test and the inference benchmark.

use shared::quant::{ActorLayer as Layer, FloatLayer};

/// Deterministic xorshift in [-1, 1).
fn uniform(s: &mut u64) -> f32 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    ((*s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
}

/// `dims = [29, 512, 512, 5]`: weights and biases U(-1/sqrt(in), 1/sqrt(in)) (torch.nn.Linear's
/// default), seeded.
pub fn random_actor(dims: &[usize], seed: u64) -> Vec<Layer> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    dims.windows(2)
        .map(|d| {
            let k = 1.0 / (d[0] as f32).sqrt();
            Layer {
                inputs: d[0],
                outputs: d[1],
                weights: (0..d[0] * d[1]).map(|_| uniform(&mut s) * k).collect(),
                bias: (0..d[1]).map(|_| uniform(&mut s) * k).collect(),
            }
        })
        .collect()
}

pub fn float_layers(layers: &[Layer]) -> Vec<FloatLayer<'_>> {
    layers.iter().map(Layer::view).collect()
}

/// Plain f32 forward (f64 accumulation), the float reference without tch.
pub fn forward_f32(layers: &[Layer], x: &[f32]) -> Vec<f32> {
    let mut a: Vec<f32> = x.to_vec();
    for (i, l) in layers.iter().enumerate() {
        let mut o = vec![0f32; l.outputs];
        for (r, out) in o.iter_mut().enumerate() {
            let row = &l.weights[r * l.inputs..(r + 1) * l.inputs];
            let s: f64 = l.bias[r] as f64
                + row
                    .iter()
                    .zip(&a)
                    .map(|(w, v)| *w as f64 * *v as f64)
                    .sum::<f64>();
            *out = if i + 1 < layers.len() {
                (s as f32).max(0.0)
            } else {
                s as f32
            };
        }
        a = o;
    }
    a
}
