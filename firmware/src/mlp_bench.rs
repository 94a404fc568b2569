//! `mlp` mode: instructions per MAC of the actor's forward pass.
//!
//! Reads a policy blob (built on the host with `shared::quant::quantize_into`),
//! runs [`REPS`] forward passes on pseudo-random observations through
//! `agent_core`'s MLP (what the image's control step runs) and through the
//! SMLAD kernel (`agent_core::mlp_smlad`, re-exported as [`crate::smlad`]), checks that both give
//! the logits of the portable reference `shared::quant::forward_q` (on this target `Mlp::act` is
//! the SMLAD kernel itself, so comparing those two alone would compare the kernel with itself),
//! and writes the instruction counts to the stats file.
use crate::icount::{self, Scale};
use crate::out::{error, Error, StatsFile};
use crate::semihosting::File;
use crate::smlad;
use agent_core::mlp::Mlp;
use shared::quant::{forward_q, quantize_input, BlobView};
use shared::OBS_DIM;

/// Forward passes per figure.
pub const REPS: u32 = 16;

/// Largest blob the bench reads.
pub const BLOB_CAP: usize = 300 * 1024;

static mut BLOB: [u8; BLOB_CAP] = [0; BLOB_CAP];
static mut SCRATCH: smlad::Scratch = smlad::Scratch::new();
static mut MLP: Mlp = Mlp::new();
/// Activation buffers of the portable reference (hidden layers up to 512 wide).
static mut REF_A: [i16; 512] = [0; 512];
static mut REF_B: [i16; 512] = [0; 512];

/// agent-core's MLP, as the control step runs it.
fn agent_mlp(view: &BlobView<'_>, x: &[i16], mlp: &mut Mlp) -> Option<[i32; shared::N_ACTIONS]> {
    mlp.act(view, x).map(|(_, logits)| logits)
}

/// xorshift32: deterministic observations in [-1.5, 1.5).
fn next_obs(seed: &mut u32) -> f32 {
    *seed ^= *seed << 13;
    *seed ^= *seed >> 17;
    *seed ^= *seed << 5;
    ((*seed >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0) * 1.5
}

pub fn run(input: File, stats: &mut StatsFile, scale: &Scale) -> Result<(), Error> {
    // SAFETY: `run` is called once, from `main`; nothing else touches these statics.
    let (blob, scratch, mlp, ref_a, ref_b) = unsafe {
        (
            &mut *core::ptr::addr_of_mut!(BLOB),
            &mut *core::ptr::addr_of_mut!(SCRATCH),
            &mut *core::ptr::addr_of_mut!(MLP),
            &mut *core::ptr::addr_of_mut!(REF_A),
            &mut *core::ptr::addr_of_mut!(REF_B),
        )
    };
    let n = input.read(blob);
    if n == BLOB_CAP {
        return Err(error(format_args!(
            "mlp: blob larger than {BLOB_CAP} bytes"
        )));
    }
    let view = BlobView::parse(&blob[..n])
        .map_err(|e| error(format_args!("mlp: blob of {n} bytes rejected: {e}")))?;
    let mut seed = 0x1234_5678u32;
    let (mut t_core, mut t_smlad, mut t_hidden, mut hidden_macs) = (0u64, 0u64, 0u64, 0u64);
    for rep in 0..REPS {
        let mut x = [0i16; OBS_DIM];
        for v in x.iter_mut() {
            *v = quantize_input(next_obs(&mut seed), view.input_shift());
        }
        let x = &x[..view.inputs().min(OBS_DIM)];
        let t0 = icount::now();
        let reference = agent_mlp(&view, x, mlp);
        let t1 = icount::now();
        let fast = smlad::forward(&view, x, scratch);
        let t2 = icount::now();
        t_core += icount::ticks_between(t0, t1) as u64;
        t_smlad += icount::ticks_between(t1, t2) as u64;
        if reference.is_none() || reference != fast.ok() {
            return Err(error(format_args!(
                "mlp: SMLAD logits differ from agent-core's on pass {rep}"
            )));
        }
        let portable = forward_q::<i16>(&view, x, ref_a, ref_b).ok();
        if portable.is_none() || portable != reference {
            return Err(error(format_args!(
                "mlp: agent-core's logits differ from the portable shared::quant::forward_q on pass {rep}"
            )));
        }
        // The widest hidden x hidden layer alone: the inner loop's figure.
        if let (Some(l), true) = (view.layer(1), view.shapes().len() > 2) {
            let t3 = icount::now();
            smlad::layer_only(&l, scratch);
            t_hidden += icount::ticks_between(t3, icount::now()) as u64;
            hidden_macs += (l.inputs * l.outputs) as u64;
        }
    }
    let macs = view.macs() as u64 * REPS as u64;
    stats.put("mlp_macs_per_forward", view.macs() as u64);
    stats.put("mlp_reps", REPS as u64);
    stats.put("mlp_core_instr_total", scale.instr(t_core));
    stats.put("mlp_smlad_instr_total", scale.instr(t_smlad));
    stats.put("mlp_smlad_hidden_layer_instr_total", scale.instr(t_hidden));
    stats.put("mlp_smlad_hidden_layer_macs_total", hidden_macs);
    stats.put("mlp_macs_total", macs);
    Ok(())
}
