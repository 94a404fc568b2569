//! Training on generated worlds (`[map.generator]` of an experiment, docs/trainer.md): which
//! world is active when.
//!
//! The world is a pure function of the sim's step, so the sim and the trainer agree without any
//! message, in one process or two: with `P = every_episodes * episode_steps`, world `k` is
//! active while the sim's step count `t` (steps done; the robot-local step a transition carries)
//! is in `[k P, (k + 1) P)`, and world `k` is `generate(kind, size_k, seed + k)` with its size
//! drawn from the configured ranges by its own RNG stream.

use super::{generate_map, GenError, GenSpec, Kind, MAX_SIZE, MIN_SIZE};
use crate::map::Map;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// RNG stream kind of the world sizes (see [`Rng::stream`]).
const STREAM_SIZE: u64 = 103;

/// `[map.generator]`: every key optional.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeneratorConfig {
    pub kind: Kind,
    /// Width range `[min, max]` (m), within [4, 30].
    pub width: [f32; 2],
    /// Height range `[min, max]` (m), within [4, 30].
    pub height: [f32; 2],
    /// World k is generated from seed `seed + k`.
    pub seed: u64,
    /// A new world every this many episodes of `sim.episode_steps` steps.
    pub every_episodes: u32,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        GeneratorConfig {
            kind: Kind::Mixed,
            width: [8.0, 16.0],
            height: [8.0, 16.0],
            seed: 1,
            every_episodes: 20,
        }
    }
}

impl GeneratorConfig {
    /// Checks the ranges. Err: (field under `map.generator`, message with what is accepted).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (field, r) in [("width", self.width), ("height", self.height)] {
            let ok = r
                .iter()
                .all(|v| v.is_finite() && (MIN_SIZE..=MAX_SIZE).contains(v));
            if !ok || r[0] > r[1] {
                return Err((
                    field,
                    format!(
                        "[{}, {}]: must be [min, max] metres with {MIN_SIZE} <= min <= max <= {MAX_SIZE}",
                        r[0], r[1]
                    ),
                ));
            }
        }
        if self.every_episodes == 0 {
            return Err(("every_episodes", "must be at least 1".into()));
        }
        Ok(())
    }
}

/// The worlds of a run, and when each is active.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSchedule {
    cfg: GeneratorConfig,
    period: u64,
}

impl WorldSchedule {
    /// The schedule of `cfg` with episodes of `episode_steps` steps.
    pub fn new(cfg: &GeneratorConfig, episode_steps: u32) -> Result<WorldSchedule, String> {
        cfg.validate()
            .map_err(|(f, m)| format!("map.generator.{f}: {m}"))?;
        Ok(WorldSchedule {
            cfg: cfg.clone(),
            period: (cfg.every_episodes as u64 * episode_steps.max(1) as u64).max(1),
        })
    }

    pub fn config(&self) -> &GeneratorConfig {
        &self.cfg
    }

    /// Steps each world is active for.
    pub fn period_steps(&self) -> u64 {
        self.period
    }

    /// The world active at sim step `step` (steps done when a frame was sensed; for a
    /// transition its `step`, the step its pose and ranges were sensed at).
    pub fn world_at(&self, step: u64) -> u64 {
        step / self.period
    }

    /// The first step of world `k`.
    pub fn first_step(&self, k: u64) -> u64 {
        k.saturating_mul(self.period)
    }

    /// What world `k` is: its size drawn uniformly from the ranges (in 0.05 m cells), seed + k.
    pub fn spec(&self, k: u64) -> GenSpec {
        let mut rng = Rng::stream(self.cfg.seed, STREAM_SIZE, k);
        let mut side = |r: [f32; 2]| {
            let v = rng.range_f32(r[0], r[1]);
            ((v / super::grid::CELL).round() * super::grid::CELL).clamp(r[0], r[1])
        };
        let width = side(self.cfg.width);
        let height = side(self.cfg.height);
        GenSpec {
            kind: self.cfg.kind,
            width,
            height,
            seed: self.cfg.seed.wrapping_add(k),
        }
    }

    /// The map of world `k`.
    pub fn map(&self, k: u64) -> Result<Map, GenError> {
        generate_map(&self.spec(k))
    }
}
