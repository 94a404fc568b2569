//! What the cloud sends down (Algorithm 2, lines 15-19): the actor quantised with the shared
//! quantiser (`shared::quant`, bit-identical to what the robot runs; nearest rounding, or the
//! error-compensating rounding with `broadcast.error_compensating`), split into
//! HMAC-authenticated [`PolicyChunk`]s after a [`PolicyHeader`]; the Phase 1 map tiles; and the
//! trainer's lockstep heartbeats.
//!
//! STAPP trains one actor per robot: its policies go out addressed to each robot (`target` = robot
//! id); the shared policy of CMA-SA&CC and MADPG-TDEC goes to [`shared::ALL_ROBOTS`].

use crate::learner::ActorLayer;
use sha2::{Digest, Sha256};
use shared::quant::{quantize_with_scratch, scratch_len, FloatLayer};
use shared::{
    encode, AuthKey, Heartbeat, MapTile, Message, PolicyChunk, PolicyHeader, Role, CHUNK_BYTES,
    MAX_FRAME, OBS_DIM,
};
use transport::FrameTx;

/// Builds and sends the trainer's frames under the run's id and key.
pub struct Broadcaster {
    run_id: u64,
    key: AuthKey,
    /// The envelope counter of every frame sent (policy, map, heartbeat), from
    /// [`transport::host_seq_start`], so a resumed trainer's frames are newer than
    /// its predecessor's at robots that kept running.
    seq: u64,
    version: u32,
    blob: Vec<u8>,
    frame: Vec<u8>,
    /// Work space of the error-compensating quantiser; empty = nearest rounding.
    scratch: Vec<f64>,
    /// Frames sent, by kind (for the summary).
    pub policies_sent: u64,
    pub tiles_sent: u64,
}

impl Broadcaster {
    /// `last_version`: the version broadcast before (resume continues above it, so robots that
    /// kept running accept the new policies).
    pub fn new(run_id: u64, key: AuthKey, last_version: u32) -> Broadcaster {
        Broadcaster {
            run_id,
            key,
            seq: transport::host_seq_start(),
            version: last_version,
            blob: Vec::new(),
            frame: vec![0; MAX_FRAME],
            scratch: Vec::new(),
            policies_sent: 0,
            tiles_sent: 0,
        }
    }

    /// The broadcaster a run's config asks for: error-compensating rounding when
    /// `broadcast.error_compensating` (for layers as wide as the config's), nearest otherwise.
    /// The trainer and `eval` both build theirs here, so an evaluation quantises like training.
    pub fn for_run(
        cfg: &crate::config::ExperimentConfig,
        run_id: u64,
        key: AuthKey,
        last_version: u32,
    ) -> Broadcaster {
        let mut bc = Broadcaster::new(run_id, key, last_version);
        if cfg.broadcast.error_compensating {
            let widest = cfg.learner.hidden.iter().copied().max().unwrap_or(0);
            bc.use_error_compensation(widest.max(OBS_DIM));
        }
        bc
    }

    /// Quantise with error-compensating rounding (`shared::quant::quantize_with_scratch`: 99.9 %
    /// argmax agreement with the float actor instead of ~99.1 % for nearest rounding, at a few ms
    /// per 64-wide policy and ~1 s per 512-wide one) for layers up to `widest_input` inputs.
    pub fn use_error_compensation(&mut self, widest_input: usize) {
        self.scratch = vec![0.0; scratch_len(widest_input)];
    }

    pub fn version(&self) -> u32 {
        self.version
    }

    fn send(&mut self, msg: &Message, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        let n = encode(msg, self.run_id, self.seq, &self.key, &mut self.frame)
            .map_err(|e| anyhow::anyhow!("encoding a {:?} frame: {e:?}", shared::Kind::of(msg)))?;
        self.seq = self.seq.saturating_add(1);
        tx.send(&self.frame[..n])?;
        Ok(())
    }

    /// Quantises `layers` and sends header + chunks to `target`. Returns the version sent.
    pub fn send_policy(
        &mut self,
        layers: &[ActorLayer],
        target: u16,
        calib: &[[f32; OBS_DIM]],
        tx: &mut dyn FrameTx,
    ) -> anyhow::Result<u32> {
        let version = self.version.wrapping_add(1);
        let (header, chunks) = self.build_policy(layers, target, version, calib)?;
        self.send(&Message::PolicyHeader(header), tx)?;
        for c in chunks {
            self.send(&Message::PolicyChunk(c), tx)?;
        }
        self.version = version;
        self.policies_sent += 1;
        Ok(version)
    }

    /// The header and chunks of one policy (no sending; tests and benchmarks).
    pub fn build_policy(
        &mut self,
        layers: &[ActorLayer],
        target: u16,
        version: u32,
        calib: &[[f32; OBS_DIM]],
    ) -> anyhow::Result<(PolicyHeader, Vec<PolicyChunk>)> {
        let float: Vec<FloatLayer> = layers.iter().map(ActorLayer::view).collect();
        let shapes: Vec<shared::LayerShape> = layers
            .iter()
            .map(|l| shared::LayerShape {
                inputs: l.inputs as u16,
                outputs: l.outputs as u16,
            })
            .collect();
        let len = shared::quant::blob_len(&shapes);
        self.blob.resize(len, 0);
        // A neutral calibration point when no observation has arrived yet.
        let fallback = [[0.5f32; OBS_DIM]];
        let calib = if calib.is_empty() {
            &fallback[..]
        } else {
            calib
        };
        let info = quantize_with_scratch(&float, calib, &mut self.blob, &mut self.scratch)
            .map_err(|e| anyhow::anyhow!("quantising the actor: {e}"))?;
        let blob = &self.blob[..info.blob_len];
        let count = blob.len().div_ceil(CHUNK_BYTES);
        anyhow::ensure!(
            count <= u16::MAX as usize,
            "policy blob of {} bytes needs too many chunks",
            blob.len()
        );
        let header = PolicyHeader {
            target,
            version,
            layers: info.shapes.clone(),
            input_shift: info.input_shift,
            blob_len: blob.len() as u32,
            chunk_count: count as u16,
            blob_sha256: Sha256::digest(blob).into(),
        };
        let chunks = blob
            .chunks(CHUNK_BYTES)
            .enumerate()
            .map(|(i, c)| PolicyChunk {
                target,
                version,
                index: i as u16,
                count: count as u16,
                // chunks() of CHUNK_BYTES never exceeds the capacity.
                bytes: heapless::Vec::from_slice(c).unwrap_or_default(),
            })
            .collect();
        Ok((header, chunks))
    }

    /// Sends every tile of the Phase 1 map (Algorithm 2, line 16).
    pub fn send_map(&mut self, tiles: Vec<MapTile>, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        for t in tiles {
            self.send(&Message::MapTile(t), tx)?;
            self.tiles_sent += 1;
        }
        Ok(())
    }

    /// The trainer's heartbeat for `step`: in lockstep the sim steps again only after it.
    pub fn send_heartbeat(
        &mut self,
        step: u64,
        time_ms: u64,
        tx: &mut dyn FrameTx,
    ) -> anyhow::Result<()> {
        self.send(
            &Message::Heartbeat(Heartbeat {
                role: Role::Trainer,
                step,
                time_ms,
                rejected: 0,
            }),
            tx,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::Calibration;

    fn layers(seed: u32) -> Vec<ActorLayer> {
        let mut s = seed;
        let mut rnd = move || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        let mut mk = |i: usize, o: usize| ActorLayer {
            inputs: i,
            outputs: o,
            weights: (0..i * o).map(|_| rnd() * 0.4).collect(),
            bias: (0..o).map(|_| rnd() * 0.1).collect(),
        };
        vec![mk(OBS_DIM, 64), mk(64, 64), mk(64, 5)]
    }

    #[test]
    fn chunks_reassemble_to_a_blob_the_robot_runs_like_the_float_actor() {
        let key = AuthKey::new([3; 32]);
        let mut b = Broadcaster::new(42, key, 0);
        let ls = layers(7);
        let mut calib = Calibration::new(64);
        let obs: Vec<[f32; OBS_DIM]> = (0..64)
            .map(|k| core::array::from_fn(|i| ((k * 31 + i * 17) % 100) as f32 / 100.0))
            .collect();
        for o in &obs {
            calib.push(o);
        }
        let (h, chunks) = b
            .build_policy(&ls, shared::ALL_ROBOTS, 1, calib.samples())
            .unwrap();
        assert_eq!(h.chunk_count as usize, chunks.len());
        let blob: Vec<u8> = chunks
            .iter()
            .flat_map(|c| c.bytes.iter().copied())
            .collect();
        assert_eq!(blob.len(), h.blob_len as usize);
        assert_eq!(<[u8; 32]>::from(Sha256::digest(&blob)), h.blob_sha256);
        // The fixed-point actor agrees with the float actor's argmax on most observations.
        let mut scratch = vec![0i32; 4096];
        let mut agree = 0;
        for o in &obs {
            let q = shared::quant::forward_fixed(&blob, o, &mut scratch).unwrap();
            let qa = shared::quant::argmax(&q);
            let mut x: Vec<f32> = o.to_vec();
            for (li, l) in ls.iter().enumerate() {
                let mut y = l.bias.clone();
                for (r, yv) in y.iter_mut().enumerate() {
                    *yv += (0..l.inputs)
                        .map(|c| l.weights[r * l.inputs + c] * x[c])
                        .sum::<f32>();
                    if li + 1 < ls.len() {
                        *yv = yv.max(0.0);
                    }
                }
                x = y;
            }
            let fa = x
                .iter()
                .enumerate()
                .fold(0, |b, (i, v)| if *v > x[b] { i } else { b });
            agree += (qa as usize == fa) as usize;
        }
        assert!(agree >= 60, "quantised argmax agrees on {agree}/64");
    }

    #[test]
    fn sent_frames_verify_only_under_the_runs_key() {
        let key = AuthKey::new([9; 32]);
        let mut b = Broadcaster::new(5, key, 10);
        let mut sink = transport::mem::Collected::default();
        let v = b.send_policy(&layers(1), 1, &[], &mut sink).unwrap();
        assert_eq!(v, 11);
        let n = sink.0.len();
        assert!(n >= 2);
        let mut last = shared::replay::LastSeq::NEW;
        for f in &sink.0 {
            let (h, m) = shared::decode(f, 5, &key).unwrap();
            assert!(last.accept(h.seq), "every frame newer than the one before");
            match m {
                Message::PolicyHeader(h) => assert_eq!((h.target, h.version), (1, 11)),
                Message::PolicyChunk(c) => assert_eq!((c.target, c.version), (1, 11)),
                other => panic!("unexpected {other:?}"),
            }
            assert!(shared::decode(f, 5, &AuthKey::new([8; 32])).is_err());
            assert!(shared::decode(f, 6, &key).is_err());
        }
        b.send_heartbeat(3, 0, &mut sink).unwrap();
        let (h, m) = shared::decode(sink.0.last().unwrap(), 5, &key).unwrap();
        assert!(last.accept(h.seq));
        assert_eq!(
            m,
            Message::Heartbeat(Heartbeat {
                role: Role::Trainer,
                step: 3,
                time_ms: 0,
                rejected: 0
            })
        );
    }
}
