//! The fixed-point actor pi(s): int8 weights, per-output-row integer multiplier and shift, int32
//! accumulation, ReLU, argmax over the 5 actions. Integer-only: it runs on cores without an FPU.
//! Shapes are data (inputs 20..=64, hidden <= 512) read from the policy blob in caller-provided
//! storage; the kernel is `shared::quant::layer_forward`, the same code the trainer's reference
//! `forward_fixed` runs, so both agree bit for bit. Two drop-in kernels with the same bits: SMLAD
//! on a Cortex-M4 (`mlp_smlad`, feature `dsp`) and AVX2 on x86-64 hosts that have it ([`avx2`]).

#[cfg(not(all(target_arch = "arm", feature = "dsp")))]
use shared::quant::MAX_WIDTH;
use shared::quant::{BlobView, MAX_INPUTS};
use shared::N_ACTIONS;

/// The AVX2 kernel for x86-64 hosts, chosen at run time (bit-identical to the portable one).
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
pub mod avx2;

/// Activation scratch for one forward pass (two ping-pong buffers of the widest layer).
pub struct Mlp {
    #[cfg(not(all(target_arch = "arm", feature = "dsp")))]
    a: [i16; MAX_WIDTH],
    #[cfg(not(all(target_arch = "arm", feature = "dsp")))]
    b: [i16; MAX_WIDTH],
    /// Scratch of the Cortex-M4 SMLAD kernel (feature `dsp`, ARM only; +3 KB).
    #[cfg(all(target_arch = "arm", feature = "dsp"))]
    smlad: crate::mlp_smlad::Scratch,
}

impl Default for Mlp {
    fn default() -> Self {
        Self::new()
    }
}

impl Mlp {
    pub const fn new() -> Self {
        Mlp {
            #[cfg(not(all(target_arch = "arm", feature = "dsp")))]
            a: [0; MAX_WIDTH],
            #[cfg(not(all(target_arch = "arm", feature = "dsp")))]
            b: [0; MAX_WIDTH],
            #[cfg(all(target_arch = "arm", feature = "dsp"))]
            smlad: crate::mlp_smlad::Scratch::new(),
        }
    }

    /// Logits and argmax for the fixed-point input `x_q` (see `observation::to_fixed`). `None` only
    /// if the blob view is inconsistent with the scratch (cannot happen for a parsed view).
    pub fn act(&mut self, view: &BlobView<'_>, x_q: &[i16]) -> Option<(u8, [i32; N_ACTIONS])> {
        let n = view.inputs().min(MAX_INPUTS).min(x_q.len());
        // On a Cortex-M4 with the `dsp` feature: the SMLAD kernel, bit-identical to `forward_q`.
        #[cfg(all(target_arch = "arm", feature = "dsp"))]
        let logits = crate::mlp_smlad::forward(view, &x_q[..n], &mut self.smlad).ok()?;
        // On an x86-64 host with AVX2 (asked once at run time): the AVX2 kernel, bit-identical.
        #[cfg(target_arch = "x86_64")]
        let logits = match avx2::forward(view, &x_q[..n], &mut self.a, &mut self.b) {
            Some(r) => r.ok()?,
            None => shared::quant::forward_q(view, &x_q[..n], &mut self.a, &mut self.b).ok()?,
        };
        #[cfg(not(any(target_arch = "x86_64", all(target_arch = "arm", feature = "dsp"))))]
        let logits = shared::quant::forward_q(view, &x_q[..n], &mut self.a, &mut self.b).ok()?;
        Some((shared::quant::argmax(&logits), logits))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::quant::{forward_fixed, quantize_into, FloatLayer};
    use shared::OBS_DIM;

    #[test]
    fn matches_the_shared_reference_bit_for_bit() {
        let mut w0 = [0f32; OBS_DIM * 32];
        let mut w1 = [0f32; 32 * N_ACTIONS];
        for (i, w) in w0.iter_mut().enumerate() {
            *w = ((i * 37 % 101) as f32 - 50.0) / 200.0;
        }
        for (i, w) in w1.iter_mut().enumerate() {
            *w = ((i * 53 % 97) as f32 - 48.0) / 150.0;
        }
        let b0 = [0.01f32; 32];
        let b1 = [0.0f32, 0.1, -0.1, 0.2, 0.0];
        let layers = [
            FloatLayer {
                inputs: OBS_DIM,
                outputs: 32,
                weights: &w0,
                bias: &b0,
            },
            FloatLayer {
                inputs: 32,
                outputs: N_ACTIONS,
                weights: &w1,
                bias: &b1,
            },
        ];
        let mut blob = [0u8; 4096];
        let info = quantize_into(&layers, &[], &mut blob).unwrap();
        let blob = &blob[..info.blob_len];
        let view = BlobView::parse(blob).unwrap();
        let mut mlp = Mlp::new();
        for k in 0..50 {
            let obs: [f32; OBS_DIM] =
                core::array::from_fn(|i| ((i * 7 + k * 13) % 23) as f32 / 11.0 - 0.5);
            let mut x = [0i16; OBS_DIM];
            crate::observation::to_fixed(&obs, view.input_shift(), &mut x);
            let (a, logits) = mlp.act(&view, &x).unwrap();
            let mut scratch = [0i32; 2 * 32 + MAX_INPUTS];
            let r = forward_fixed(blob, &obs, &mut scratch).unwrap();
            assert_eq!(logits, r);
            assert_eq!(a, shared::quant::argmax(&r));
        }
    }
}
