//! The learners' own seeded random source (SplitMix64).
//!
//! libtorch's generator is process-global: two learners in one process (parallel tests, an
//! evaluation beside a run) would draw from the same stream and lose reproducibility. Every random
//! choice of a learner (initial weights, minibatch indices, Gumbel noise) comes from this instead,
//! and its state is saved in checkpoints.

/// SplitMix64 (Steele, Lea, Flood 2014): tiny, fast, full period 2^64, good enough for sampling.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    pub state: u64,
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x5DEE_CE66_D1CE_4E5B,
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (Lemire's multiply-shift; bias below 2^-32 for the sizes used here).
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// Uniform in the open interval (0, 1).
    pub fn open01(&mut self) -> f32 {
        (((self.next_u64() >> 40) as f32) + 0.5) / (1u64 << 24) as f32
    }

    /// Uniform in `[-bound, bound]`.
    pub fn uniform_sym(&mut self, bound: f32) -> f32 {
        (self.open01() * 2.0 - 1.0) * bound
    }

    /// A standard Gumbel sample, -ln(-ln U).
    pub fn gumbel(&mut self) -> f32 {
        -(-self.open01().ln()).ln()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn below_covers_range_evenly() {
        let mut r = Rng::new(7);
        let mut c = [0u32; 5];
        for _ in 0..50_000 {
            c[r.below(5)] += 1;
        }
        for k in c {
            assert!((9_000..11_000).contains(&k), "{c:?}");
        }
    }

    #[test]
    fn same_seed_same_stream() {
        let (mut a, mut b) = (Rng::new(3), Rng::new(3));
        assert!((0..100).all(|_| a.next_u64() == b.next_u64()));
        assert_ne!(Rng::new(3).next_u64(), Rng::new(4).next_u64());
    }

    #[test]
    fn open01_is_open() {
        let mut r = Rng::new(1);
        assert!((0..100_000).map(|_| r.open01()).all(|u| u > 0.0 && u < 1.0));
    }
}
