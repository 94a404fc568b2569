//! The observations that calibrate the quantiser's activation scales (`shared::quant`).
//!
//! The trainer keeps the latest observations the robots sent (a ring buffer) and quantises every
//! broadcast policy with them. The checkpoint stores that set (`checkpoint/calibration.json`), so
//! `host-trainer eval` quantises the checkpoint's actor exactly as the trainer last did and tests
//! the policy the robots ran. A checkpoint without the file (written before it existed) is
//! calibrated on observations recorded in the evaluation's own world with the self-advice
//! module driving: real observations, unlike a synthetic set, whose activation ranges can be far
//! from the robots' and then change the argmax of the quantised actor.

use anyhow::Context;
use shared::{decode, AuthKey, Message, OBS_DIM};
use std::path::Path;

/// File name inside the checkpoint directory.
pub const FILE: &str = "calibration.json";

/// Recent observations: a ring buffer.
#[derive(Debug, Clone)]
pub struct Calibration {
    obs: Vec<[f32; OBS_DIM]>,
    cap: usize,
    next: usize,
}

impl Calibration {
    pub fn new(cap: usize) -> Calibration {
        Calibration {
            obs: Vec::with_capacity(cap.max(1)),
            cap: cap.max(1),
            next: 0,
        }
    }
    /// Keeps `o` if all its values are finite.
    pub fn push(&mut self, o: &[f32; OBS_DIM]) {
        if !o.iter().all(|v| v.is_finite()) {
            return;
        }
        if self.obs.len() < self.cap {
            self.obs.push(*o);
        } else {
            self.obs[self.next] = *o;
        }
        self.next = (self.next + 1) % self.cap;
    }
    pub fn samples(&self) -> &[[f32; OBS_DIM]] {
        &self.obs
    }

    /// Writes the samples (oldest first) as a JSON array of arrays, atomically.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let (new, old) = self.obs.split_at(self.next.min(self.obs.len()));
        let ordered: Vec<Vec<f32>> = old.iter().chain(new).map(|o| o.to_vec()).collect();
        crate::run_dir::write_atomic(path, &serde_json::to_vec(&ordered)?)
    }

    /// Reads a file written by [`Calibration::save`]; `Ok(None)` when there is none.
    pub fn load(path: &Path) -> anyhow::Result<Option<Calibration>> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let rows: Vec<Vec<f32>> = serde_json::from_slice(&bytes).with_context(|| {
            format!(
                "{}: expected a JSON array of observations of {OBS_DIM} numbers",
                path.display()
            )
        })?;
        let mut c = Calibration::new(rows.len());
        for (i, r) in rows.iter().enumerate() {
            let o: [f32; OBS_DIM] = r.as_slice().try_into().map_err(|_| {
                anyhow::anyhow!(
                    "{}: observation {i} has {} values, expected {OBS_DIM}",
                    path.display(),
                    r.len()
                )
            })?;
            c.push(&o);
        }
        Ok(Some(c))
    }
}

/// Records up to `cap` observations from the transitions `sim`'s robots send in `steps` steps
/// (frames of run `run_id`, decoded with `key`; others are ignored).
pub fn record(
    sim: &mut sim_host::sim::Sim,
    steps: u32,
    cap: usize,
    run_id: u64,
    key: &AuthKey,
) -> Calibration {
    let mut c = Calibration::new(cap);
    let none: [&[u8]; 0] = [];
    for _ in 0..steps {
        let out = sim.step(&none);
        for f in out.to_cloud.iter() {
            if let Ok((_, Message::Transition(t))) = decode(f, run_id, key) {
                c.push(&t.obs);
            }
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_keeps_the_latest_finite_samples() {
        let mut c = Calibration::new(2);
        c.push(&[1.0; OBS_DIM]);
        c.push(&[f32::NAN; OBS_DIM]);
        c.push(&[2.0; OBS_DIM]);
        c.push(&[3.0; OBS_DIM]);
        let s: Vec<f32> = c.samples().iter().map(|o| o[0]).collect();
        assert_eq!(s, vec![3.0, 2.0]);
    }

    /// Observations recorded with the advisor driving are real ones: as many as asked, finite,
    /// and varied (a synthetic set was the cause of evaluations that crashed every episode).
    #[test]
    fn record_collects_the_robots_observations() {
        let map = sim_host::map::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../maps/env1.toml"
        )))
        .unwrap();
        let key = AuthKey::new([7; 32]);
        let mut agent = agent_core::AgentConfig {
            run_id: 9,
            auth_key: Some(key),
            driver: agent_core::Driver::Advice,
            ..Default::default()
        };
        agent.eval = true;
        let sim_cfg = sim_host::config::SimConfig::default();
        let mut sim = sim_host::sim::Sim::new(&map, &sim_cfg, &agent, 2, 5).unwrap();
        let c = record(&mut sim, 40, 64, 9, &key);
        assert_eq!(c.samples().len(), 64);
        assert!(c.samples().iter().flatten().all(|v| v.is_finite()));
        let first = c.samples()[0];
        assert!(c.samples().iter().any(|o| o != &first));
        // Another run's frames: nothing is taken.
        let mut sim = sim_host::sim::Sim::new(&map, &sim_cfg, &agent, 2, 5).unwrap();
        assert!(record(&mut sim, 10, 64, 10, &key).samples().is_empty());
    }

    #[test]
    fn save_and_load_give_the_same_samples_and_bad_files_say_why() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(FILE);
        assert!(Calibration::load(&p).unwrap().is_none());
        let mut c = Calibration::new(3);
        for k in 0..5 {
            let mut o = [0.25f32; OBS_DIM];
            o[0] = k as f32 + 0.1;
            c.push(&o);
        }
        c.save(&p).unwrap();
        let back = Calibration::load(&p).unwrap().unwrap();
        let firsts: Vec<f32> = back.samples().iter().map(|o| o[0]).collect();
        // Oldest first: 2.1, 3.1, 4.1 (bit-exact through JSON).
        assert_eq!(firsts, vec![2.1, 3.1, 4.1]);
        let mut sorted: Vec<f32> = c.samples().iter().map(|o| o[0]).collect();
        sorted.sort_by(f32::total_cmp);
        assert_eq!(firsts, sorted);
        std::fs::write(&p, "[[1.0, 2.0]]").unwrap();
        let e = format!("{:#}", Calibration::load(&p).unwrap_err());
        assert!(e.contains("observation 0 has 2 values"), "{e}");
        std::fs::write(&p, "{").unwrap();
        assert!(Calibration::load(&p).is_err());
    }
}
