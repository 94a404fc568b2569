//! The policy quantiser (float -> fixed point) and the policy blob layout.
//! Used by the trainer (to build a blob) and agent-core (to run it); see `docs/quantisation.md`.
//!
//! Both the trainer (which builds a blob) and the robot (which runs it) use this
//! module, so they agree bit for bit: [`forward_fixed`] is the reference and the
//! robot's `agent_core::mlp` calls the same integer kernel ([`layer_forward`]).
//!
//! # Number format
//! - weights: int8 per output row, `w_q ~ w / s_w[row]`, `s_w[row]` chosen by calibration-weighted
//!   MSE in [0.7, 1] x max|w_row| / 127; rounding to nearest, or error-compensating with
//!   [`quantize_with_scratch`] (module `rounding`, docs/quantisation.md);
//! - activations: signed 16-bit, at most [`ACT_MAX`] in magnitude; the input is
//!   `x_q = round(x * 2^input_shift)`, a hidden layer's output has scale `s_l` chosen from calibration;
//! - accumulation: int32 (`bias_q + sum w_q * x_q`), bias in the accumulator's scale, |bias_q| <= 2^30,
//!   so with at most [`MAX_WIDTH`] inputs the sum cannot overflow;
//! - requantisation per output row: `y = (acc * M + 2^(k-1)) >> k` in 64 bit, `M / 2^k ~ s_w s_in / s_out`,
//!   then ReLU and saturation to [0, ACT_MAX] for hidden layers; the last layer keeps int32 logits.
//!
//! # Blob layout (little endian)
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `CMQ1` |
//! | 4 | 1 | number of layers L (1..=[`MAX_LAYERS`]) |
//! | 5 | 1 | input_shift |
//! | 6 | 2 | zero |
//! | 8 | 4 | output scale (f32 bits; informational: logit ~ out_q * scale) |
//! | 12 | 4 L | shapes: inputs u16, outputs u16 |
//! | .. | per layer | int8 weights `[out][in]`, then per row bias i32, multiplier i32, shift u32 |
//!
//! # Files
//! - `blob.rs`: the blob's layout, its validation ([`check_shapes`]) and the views the kernels read
//!   ([`BlobView`], [`BlobLayout`]);
//! - `kernel.rs`: the integer kernel ([`layer_forward`], [`forward_fixed`], [`quantize_input`]);
//! - `quantise.rs`: float network -> blob ([`quantize_into`], [`quantize_with_scratch`]), with the
//!   error-compensating rounding in `rounding.rs`.
use crate::consts::{MAX_LAYERS, N_ACTIONS, OBS_DIM};
use crate::messages::LayerShape;

mod blob;
mod kernel;
mod quantise;
mod rounding;

pub use blob::*;
pub use kernel::*;
pub use quantise::*;

/// Blob magic (`CMQ1`).
pub const MAGIC: [u8; 4] = *b"CMQ1";
/// Fixed part of the blob header before the shape table.
pub const HEADER_BYTES: usize = 12;
/// Per-row requantisation record: bias i32, multiplier i32, shift u32.
pub const ROW_BYTES: usize = 12;
/// Largest activation magnitude (15 bit) so that 512 x 128 x ACT_MAX + 2^30 < 2^31.
pub const ACT_MAX: i32 = 16383;
/// Largest bias magnitude in the accumulator's scale.
pub const BIAS_MAX: i32 = 1 << 30;
/// Widest layer (the paper's hidden layers of 512, Sec. IV).
pub const MAX_WIDTH: usize = 512;
/// Input width accepted for the first layer (the observation is 29; 20..=64 allowed).
pub const MIN_INPUTS: usize = 20;
pub const MAX_INPUTS: usize = 64;
/// Largest requantisation shift.
pub const MAX_SHIFT: u32 = 62;
/// Hidden activations: the largest calibrated value maps to `ACT_MAX / ACT_HEADROOM`, so inputs
/// beyond the calibration set (a few % larger activations are common) are not clipped. Costs 0.6 bit
/// of the 15-bit range, whose rounding is far below the weights' (docs/quantisation.md: the largest
/// logit error on 10,000 sim observations drops about 3x, the mean stays).
const ACT_HEADROOM: f64 = 1.5;
/// Target magnitude of the largest calibrated logit in the output's fixed-point scale.
const LOGIT_TARGET: f64 = (1u32 << 24) as f64;

/// Why a network could not be quantised or a blob could not be run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QuantError {
    /// No layers, more than [`MAX_LAYERS`], or shapes that do not chain.
    BadLayerCount(usize),
    /// Layer `layer` has a width outside the accepted range or a last layer not of N_ACTIONS outputs.
    BadShape { layer: usize },
    /// `weights.len() != inputs * outputs` or `bias.len() != outputs`.
    BadLength { layer: usize },
    /// A weight or bias is NaN or infinite.
    NonFinite { layer: usize },
    /// The output buffer holds `have` bytes, the blob needs `need`.
    BufferTooSmall { need: usize, have: usize },
    /// Blob magic or reserved bytes wrong.
    BadMagic,
    /// The blob's length disagrees with its shape table.
    BadBlobLength { need: usize, have: usize },
    /// A requantisation record is out of range (bias, negative multiplier, shift).
    BadRow { layer: usize, row: usize },
    /// Scratch space too small: `need` values.
    Scratch { need: usize },
}

impl core::fmt::Display for QuantError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            QuantError::BadLayerCount(n) => write!(f, "{n} layers (accepted 1..={MAX_LAYERS}, chained)"),
            QuantError::BadShape { layer } => write!(
                f,
                "layer {layer}: width out of range (inputs {MIN_INPUTS}..={MAX_INPUTS}, hidden <= {MAX_WIDTH}, last = {N_ACTIONS})"
            ),
            QuantError::BadLength { layer } => write!(f, "layer {layer}: weights/bias length does not match shape"),
            QuantError::NonFinite { layer } => write!(f, "layer {layer}: non-finite weight or bias"),
            QuantError::BufferTooSmall { need, have } => write!(f, "blob needs {need} bytes, buffer has {have}"),
            QuantError::BadMagic => write!(f, "blob magic is not CMQ1"),
            QuantError::BadBlobLength { need, have } => write!(f, "blob is {have} bytes, its shapes need {need}"),
            QuantError::BadRow { layer, row } => write!(f, "layer {layer} row {row}: requantisation record out of range"),
            QuantError::Scratch { need } => write!(f, "scratch needs {need} values"),
        }
    }
}

#[cfg(test)]
mod tests;
