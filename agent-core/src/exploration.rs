//! Advice-guided exploration (docs/paper-facts.md#learning): with probability eps the robot executes
//! the self-advice action a^j instead of pi(s_t) (or, for the baselines, a uniformly random action:
//! `ExploreWith::Random`); eps is multiplied by the increase factor delta after
//! every finished episode, down to a floor. Deterministic: a xorshift RNG seeded from the config.

/// xorshift64* RNG (no state besides one word; never zero).
#[derive(Debug, Clone, Copy)]
pub struct XorShift(u64);

impl XorShift {
    pub const fn new(seed: u64) -> Self {
        XorShift(seed ^ 0x9E37_79B9_7F4A_7C15 | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// `v` clamped to [0, 1], or `d` when `v` is not finite.
const fn unit_or(v: f32, d: f32) -> f32 {
    if !v.is_finite() {
        d
    } else if v < 0.0 {
        0.0
    } else if v > 1.0 {
        1.0
    } else {
        v
    }
}

/// The exploration schedule.
#[derive(Debug, Clone, Copy)]
pub struct Exploration {
    pub eps: f32,
    decay: f32,
    floor: f32,
    enabled: bool,
    rng: XorShift,
}

impl Exploration {
    pub const fn new(enabled: bool, eps0: f32, decay: f32, floor: f32, seed: u64) -> Self {
        Exploration {
            eps: unit_or(eps0, 0.0),
            decay: unit_or(decay, 1.0),
            floor: unit_or(floor, 0.0),
            enabled,
            rng: XorShift::new(seed),
        }
    }
    /// True when this step should execute the advised action.
    pub fn explore_now(&mut self) -> bool {
        self.enabled && self.rng.next_f32() < self.eps
    }
    /// A uniformly random action index in 0..n (epsilon-greedy exploration of the baselines).
    pub fn random_action(&mut self, n: u8) -> u8 {
        if n == 0 {
            return 0;
        }
        // Multiply-shift on the top 32 bits: unbiased enough for n = 5 (bias < 2^-29).
        (((self.rng.next_u64() >> 32) * n as u64) >> 32) as u8
    }
    /// eps <- max(eps * delta, floor) (one finished episode).
    pub fn end_episode(&mut self) {
        self.eps = (self.eps * self.decay).max(self.floor);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_tracks_eps_and_decays() {
        let mut e = Exploration::new(true, 0.3, 0.5, 0.05, 42);
        let n = (0..10_000).filter(|_| e.explore_now()).count();
        assert!((2700..3300).contains(&n), "{n}");
        e.end_episode();
        assert!((e.eps - 0.15).abs() < 1e-6);
        for _ in 0..10 {
            e.end_episode();
        }
        assert_eq!(e.eps, 0.05);
    }

    #[test]
    fn random_actions_cover_every_action_evenly() {
        let mut e = Exploration::new(true, 1.0, 1.0, 1.0, 3);
        let mut counts = [0u32; 5];
        for _ in 0..10_000 {
            let a = e.random_action(5);
            assert!(a < 5);
            counts[a as usize] += 1;
        }
        assert!(
            counts.iter().all(|&c| (1800..2200).contains(&c)),
            "{counts:?}"
        );
        assert_eq!(e.random_action(0), 0);
    }

    #[test]
    fn disabled_never_explores_and_same_seed_same_sequence() {
        let mut e = Exploration::new(false, 1.0, 1.0, 1.0, 1);
        assert!((0..100).all(|_| !e.explore_now()));
        let (mut a, mut b) = (XorShift::new(7), XorShift::new(7));
        assert!((0..100).all(|_| a.next_u64() == b.next_u64()));
    }
}
