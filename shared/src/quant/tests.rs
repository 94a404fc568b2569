//! Tests of the quantiser, the blob checks and the integer kernel.

extern crate std;
use super::*;

/// Deterministic pseudo-random weights in [-a, a].
fn fill(seed: &mut u64, v: &mut [f32], a: f32) {
    for x in v.iter_mut() {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        *x = ((*seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * a;
    }
}

struct Net {
    w: [[f32; 64 * 64]; 3],
    b: [[f32; 64]; 3],
}

fn net(seed: u64) -> Net {
    let mut s = seed | 1;
    let mut n = Net {
        w: [[0.0; 64 * 64]; 3],
        b: [[0.0; 64]; 3],
    };
    for l in 0..3 {
        fill(&mut s, &mut n.w[l], 0.2);
        fill(&mut s, &mut n.b[l], 0.05);
    }
    n
}

fn layers(n: &Net) -> [FloatLayer<'_>; 3] {
    [
        FloatLayer {
            inputs: OBS_DIM,
            outputs: 64,
            weights: &n.w[0][..OBS_DIM * 64],
            bias: &n.b[0],
        },
        FloatLayer {
            inputs: 64,
            outputs: 64,
            weights: &n.w[1][..],
            bias: &n.b[1],
        },
        FloatLayer {
            inputs: 64,
            outputs: N_ACTIONS,
            weights: &n.w[2][..64 * N_ACTIONS],
            bias: &n.b[2][..N_ACTIONS],
        },
    ]
}

fn float_logits(ls: &[FloatLayer<'_>], obs: &[f32; OBS_DIM]) -> [f32; N_ACTIONS] {
    let mut a = [0f32; MAX_WIDTH];
    let mut b = [0f32; MAX_WIDTH];
    b[..OBS_DIM].copy_from_slice(obs);
    for (l, layer) in ls.iter().enumerate() {
        float_layer(
            layer,
            &b[..layer.inputs],
            &mut a[..layer.outputs],
            l + 1 < ls.len(),
        );
        b[..layer.outputs].copy_from_slice(&a[..layer.outputs]);
    }
    let mut o = [0f32; N_ACTIONS];
    o.copy_from_slice(&b[..N_ACTIONS]);
    o
}

#[test]
fn blob_len_of_paper_profile() {
    let s = [
        LayerShape {
            inputs: 29,
            outputs: 512,
        },
        LayerShape {
            inputs: 512,
            outputs: 512,
        },
        LayerShape {
            inputs: 512,
            outputs: 5,
        },
    ];
    assert_eq!(
        blob_len(&s),
        12 + 12 + 29 * 512 + 512 * 512 + 512 * 5 + 12 * (512 + 512 + 5)
    );
}

#[test]
fn quantised_logits_track_float() {
    let n = net(7);
    let ls = layers(&n);
    let mut calib = [[0f32; OBS_DIM]; 64];
    let mut s = 99u64;
    for c in calib.iter_mut() {
        fill(&mut s, c, 1.0);
    }
    let mut blob = [0u8; 16384];
    let info = quantize_into(&ls, &calib, &mut blob).unwrap();
    let blob = &blob[..info.blob_len];
    let mut scratch = [0i32; 2 * 64 + MAX_INPUTS];
    let mut agree = 0;
    for c in calib.iter() {
        let q = forward_fixed(blob, c, &mut scratch).unwrap();
        let f = float_logits(&ls, c);
        let fmax = f.iter().fold(0f32, |m, v| m.max(v.abs()));
        for k in 0..N_ACTIONS {
            let err = (q[k] as f32 * info.logit_scale() - f[k]).abs();
            assert!(
                err <= 0.02 * fmax + 1e-3,
                "logit {k}: {} vs {}",
                q[k] as f32 * info.logit_scale(),
                f[k]
            );
        }
        let fa = (0..N_ACTIONS).fold(0, |b, k| if f[k] > f[b] { k } else { b });
        agree += (argmax(&q) as usize == fa) as usize;
    }
    assert!(agree >= 62, "argmax agreement {agree}/64");
}

#[test]
fn parse_rejects_corrupt_blobs() {
    let n = net(3);
    let ls = layers(&n);
    let mut blob = [0u8; 16384];
    let info = quantize_into(&ls, &[], &mut blob).unwrap();
    let len = info.blob_len;
    assert!(BlobView::parse(&blob[..len]).is_ok());
    assert_eq!(
        BlobView::parse(&blob[..len - 1]).unwrap_err(),
        QuantError::BadBlobLength {
            need: len,
            have: len - 1
        }
    );
    let mut bad = blob;
    bad[0] = b'X';
    assert_eq!(
        BlobView::parse(&bad[..len]).unwrap_err(),
        QuantError::BadMagic
    );
    let mut bad = blob;
    bad[HEADER_BYTES + 4 * 3 - 2] = 6; // last layer outputs 6
    assert!(matches!(
        BlobView::parse(&bad[..len]),
        Err(QuantError::BadShape { layer: 2 }) | Err(QuantError::BadBlobLength { .. })
    ));
    let mut bad = blob;
    let rec = HEADER_BYTES + 12 + OBS_DIM * 64; // first row record of layer 0
    bad[rec + 8..rec + 12].copy_from_slice(&99u32.to_le_bytes());
    assert_eq!(
        BlobView::parse(&bad[..len]).unwrap_err(),
        QuantError::BadRow { layer: 0, row: 0 }
    );
}

#[test]
fn layout_rebuilds_the_same_view_and_rejects_other_headers() {
    let n = net(5);
    let ls = layers(&n);
    let mut blob = [0u8; 16384];
    let len = quantize_into(&ls, &[], &mut blob).unwrap().blob_len;
    let view = BlobView::parse(&blob[..len]).unwrap();
    let layout = view.layout();
    let again = layout.view(&blob[..len]).unwrap();
    assert_eq!(again.shapes(), view.shapes());
    assert_eq!(again.input_shift(), view.input_shift());
    for l in 0..3 {
        let (a, b) = (again.layer(l).unwrap(), view.layer(l).unwrap());
        assert_eq!((a.inputs, a.outputs, a.last), (b.inputs, b.outputs, b.last));
        assert_eq!(a.weights, b.weights);
        assert_eq!(a.rows, b.rows);
    }
    assert!(layout.view(&blob[..len - 1]).is_none());
    assert!(layout.view(&[]).is_none());
    for at in [0, 4, 5, HEADER_BYTES + 4] {
        let mut bad = blob;
        bad[at] ^= 1;
        assert!(
            layout.view(&bad[..len]).is_none(),
            "header byte {at} changed"
        );
    }
}

#[test]
fn rejects_bad_float_input() {
    let mut n = net(5);
    n.w[1][3] = f32::NAN;
    let ls = layers(&n);
    let mut blob = [0u8; 16384];
    assert_eq!(
        quantize_into(&ls, &[], &mut blob).unwrap_err(),
        QuantError::NonFinite { layer: 1 }
    );
    let n = net(5);
    let ls = layers(&n);
    let mut small = [0u8; 100];
    assert!(matches!(
        quantize_into(&ls, &[], &mut small),
        Err(QuantError::BufferTooSmall { .. })
    ));
}

#[test]
fn i16_and_i32_paths_agree() {
    let n = net(11);
    let ls = layers(&n);
    let mut blob = [0u8; 16384];
    let info = quantize_into(&ls, &[], &mut blob).unwrap();
    let view = BlobView::parse(&blob[..info.blob_len]).unwrap();
    let mut s = 5u64;
    for _ in 0..32 {
        let mut obs = [0f32; OBS_DIM];
        fill(&mut s, &mut obs, 2.5);
        let x: [i16; OBS_DIM] =
            core::array::from_fn(|i| quantize_input(obs[i], view.input_shift()));
        let (mut a, mut b) = ([0i16; 64], [0i16; 64]);
        let q16 = forward_q(&view, &x, &mut a, &mut b).unwrap();
        let mut scratch = [0i32; 2 * 64 + MAX_INPUTS];
        assert_eq!(
            q16,
            forward_fixed(&blob[..info.blob_len], &obs, &mut scratch).unwrap()
        );
    }
}

#[test]
fn input_quantisation_saturates_and_maps_nan() {
    assert_eq!(quantize_input(f32::NAN, 12), 0);
    assert_eq!(quantize_input(f32::INFINITY, 12), ACT_MAX as i16);
    assert_eq!(quantize_input(-1e9, 12), -ACT_MAX as i16);
    assert_eq!(quantize_input(0.5, 12), 2048);
}

#[test]
fn blocked_dot_equals_the_sequential_sum() {
    let mut seed = 17u64;
    let mut wf = [0f32; 600];
    let mut xf = [0f32; 600];
    fill(&mut seed, &mut wf, 128.0);
    fill(&mut seed, &mut xf, 32767.0);
    let mut w: [u8; 600] = core::array::from_fn(|i| wf[i] as i8 as u8);
    let mut x: [i16; 600] = core::array::from_fn(|i| xf[i] as i16);
    // extremes: wrapping must agree too
    w[..40].fill(0x80);
    x[..40].fill(i16::MIN);
    for n in [0, 1, 15, 16, 17, 29, 31, 32, 33, 64, 511, 512, 600] {
        let mut seq = 0i32;
        for c in 0..n {
            seq = seq.wrapping_add((w[c] as i8 as i32) * x[c] as i32);
        }
        assert_eq!(dot(&w[..n], &x[..n]), seq, "n = {n}");
        let x32: [i32; 600] = core::array::from_fn(|i| x[i] as i32);
        assert_eq!(dot(&w[..n], &x32[..n]), seq, "i32, n = {n}");
        // unequal lengths use the shorter
        assert_eq!(dot(&w[..n], &x[..]), dot(&w[..n], &x[..n]));
    }
}

#[test]
fn mse_scale_and_bias_correction_do_not_hurt() {
    // a row with one outlier: the chosen scale clips it when that lowers the error
    let mut row = [0.01f32; 64];
    row[0] = 1.0;
    let mean = [0.5f64; 64];
    let sq = [0.25f64; 64];
    let st = InputStats {
        mean: &mean,
        mean_sq: &sq,
        scale: 1.0,
        calibrated: true,
    };
    let mut q = [0u8; 64];
    let (s_w, shift) = quantize_row(&row, &st, &mut q);
    let err = |s: f64| -> f64 {
        row.iter()
            .map(|w| {
                let d = libm::round(*w as f64 / s).clamp(-127.0, 127.0) * s - *w as f64;
                d * d
            })
            .sum()
    };
    assert!(err(s_w) <= err(1.0 / 127.0) + 1e-15);
    let mean_err: f64 = row
        .iter()
        .zip(q.iter())
        .map(|(w, q)| (*q as i8 as f64 * s_w - *w as f64) * 0.5)
        .sum();
    assert!((shift - mean_err).abs() < 1e-12);
}

#[test]
fn error_compensating_rounding_lowers_the_output_error() {
    let n = net(21);
    let ls = layers(&n);
    // calibrate on 256 inputs, measure on 256 others
    let mut calib = [[0f32; OBS_DIM]; 256];
    let mut held_out = [[0f32; OBS_DIM]; 256];
    let mut s = 41u64;
    for c in calib.iter_mut().chain(held_out.iter_mut()) {
        fill(&mut s, c, 1.0);
    }
    let mse = |blob: &[u8], info: &QuantInfo| -> f64 {
        let mut scratch = [0i32; 2 * 64 + MAX_INPUTS];
        let mut e = 0.0;
        for c in held_out.iter() {
            let q = forward_fixed(blob, c, &mut scratch).unwrap();
            let f = float_logits(&ls, c);
            for k in 0..N_ACTIONS {
                let d = q[k] as f64 * info.logit_scale() as f64 - f[k] as f64;
                e += d * d;
            }
        }
        e
    };
    let mut plain = [0u8; 16384];
    let pi = quantize_into(&ls, &calib, &mut plain).unwrap();
    let ep = mse(&plain[..pi.blob_len], &pi);
    let mut errs = [0f64; 2];
    for (e, len) in errs.iter_mut().zip([2 * 64 * 64, scratch_len(64)]) {
        let mut blob = [0u8; 16384];
        let mut scratch = [0f64; 3 * 64 * 64];
        let gi = quantize_with_scratch(&ls, &calib, &mut blob, &mut scratch[..len]).unwrap();
        assert_eq!(pi.blob_len, gi.blob_len);
        assert!(BlobView::parse(&blob[..gi.blob_len]).is_ok());
        *e = mse(&blob[..gi.blob_len], &gi);
    }
    let [eg, ef] = errs;
    std::eprintln!(
        "held-out logit SSE: nearest {ep:.3e}, GPTQ {eg:.3e}, + target correction {ef:.3e}"
    );
    assert!(eg < ep, "error-compensating {eg} >= nearest {ep}");
    assert!(ef < eg, "with target correction {ef} >= without {eg}");
}

#[test]
fn error_compensating_rounding_survives_odd_calibration_data() {
    // non-finite and huge observation values, constant (dead) inputs, an all-zero row, few
    // samples (singular second-moment matrix): a valid blob, never a panic
    let mut n = net(33);
    n.w[1][..64].fill(0.0);
    let ls = layers(&n);
    let mut calib = [[0.5f32; OBS_DIM]; 5];
    calib[0][3] = f32::NAN;
    calib[1][4] = f32::INFINITY;
    calib[2][5] = -1e30;
    calib[3][6] = f32::NEG_INFINITY;
    let mut scratch = [0f64; 3 * 64 * 64];
    for len in [0, 2 * 64 * 64, scratch_len(64)] {
        for c in [&calib[..], &calib[4..], &[]] {
            let mut blob = [0u8; 16384];
            let info = quantize_with_scratch(&ls, c, &mut blob, &mut scratch[..len]).unwrap();
            let blob = &blob[..info.blob_len];
            assert!(BlobView::parse(blob).is_ok());
            let mut s = [0i32; 2 * 64 + MAX_INPUTS];
            for obs in c.iter() {
                assert!(forward_fixed(blob, obs, &mut s).is_ok());
            }
        }
    }
}

#[test]
fn multiplier_represents_ratio() {
    for m in [1e-9, 0.001, 0.37, 1.0, 3.5] {
        let (q, k) = multiplier(m);
        let back = q as f64 / (1u64 << k) as f64;
        assert!(((back - m) / m).abs() < 1e-8, "{m}: {q} >> {k}");
    }
    assert_eq!(multiplier(0.0), (0, 0));
}
