//! CMA-SA&CC, the paper's learner (Sec. III-B, Eq. 6-10; Algorithm 2).
//!
//! One global policy and one replay memory for all robots: every robot's samples go to the same
//! memory "treating them as if they came from the same agent" (Sec. III-B), so nothing grows with
//! the robot count. The critic is the JAL variation of Eq. 6: instead of the other agents'
//! actions it takes the action a^j advised by the robot's self-advice module,
//!
//!   Q(s_t, a_t, a^j_t)                                         (Eq. 6, one term per sample)
//!   y_t = r_t + gamma (1 - terminal) Q'(s_{t+1}, pi'(s_{t+1}), a^j_{t+1})        (Eq. 7, 10)
//!   L   = E[(Q(s_t, a_t, a^j_t) - y_t)^2]                                        (Eq. 9)
//!   actor: maximise E[Q(s_t, relax(pi(s_t)), a^j_t)]                              (DDPG, Sec. II-D)
//!
//! with target networks moved by tau every kappa updates (Algorithm 2, lines 9-14). Actions enter
//! the critic one-hot; a^j_{t+1} is the advised action of the same robot's next transition (see
//! `NextAdvice` and docs/learners.md).

use crate::learner::{Diverged, Learner, LearnerConfig, Losses, NextAdvice};
use crate::learners::ddpg_core::{delegate_to_core, one_hot, Core, CoreSpec, Which};
use crate::learners::{LearnerInfo, PaperColumn, Policies, RobotSetup};
use crate::replay::Sample;
use shared::{flags, Transition, N_ACTIONS, OBS_DIM};
use tch::{Kind, Tensor};

/// The registry entry: the paper's method, one policy for all robots, robots as configured.
pub const INFO: LearnerInfo = LearnerInfo {
    name: "cma-sa-cc",
    label: "CMA-SA&CC",
    build: |cfg, n, seed| Ok(Box::new(CmaSaCc::new(cfg, n, seed)?)),
    policies: Policies::Shared,
    robots: RobotSetup::AS_CONFIGURED,
    paper: Some(PaperColumn {
        column: 0,
        short: "CMA",
    }),
};

/// A robot's last sample, held until its next transition brings a^j_{t+1}.
#[derive(Debug, Clone, Copy)]
struct Pending {
    sample: Sample,
    step: u32,
    episode: u32,
}

pub struct CmaSaCc {
    core: Core,
    pending: Vec<Option<Pending>>,
}

impl CmaSaCc {
    /// Critic input: observation, one-hot executed action, one-hot advised action (the last
    /// left out with `learner.critic_advice = false`).
    fn critic_inputs(cfg: &LearnerConfig) -> usize {
        OBS_DIM + N_ACTIONS + if cfg.critic_advice { N_ACTIONS } else { 0 }
    }

    pub fn new(cfg: &LearnerConfig, n_robots: usize, seed: u64) -> anyhow::Result<Self> {
        let core = Core::new(
            cfg,
            n_robots,
            seed,
            CoreSpec {
                info: &INFO,
                actor_heads: 1,
                critic_heads: 1,
                critic_inputs: Self::critic_inputs(cfg),
                replay_width: 1,
            },
        )?;
        Ok(Self {
            core,
            pending: vec![None; n_robots],
        })
    }

    /// The weight of the advice-imitation term now (`learner.advice_imitation`, halved every
    /// `advice_imitation_halflife` updates).
    fn imitation_weight(&self) -> f64 {
        let c = &self.core.cfg;
        if c.advice_imitation == 0.0 || c.advice_imitation_halflife == 0 {
            return c.advice_imitation;
        }
        let halvings = self.core.stats.updates as f64 / c.advice_imitation_halflife as f64;
        c.advice_imitation * 0.5f64.powf(halvings)
    }

    /// Q(s, a, a^j) for `[1, B, ...]` inputs -> `[1, B]`; Q(s, a) when `advised` is `None`
    /// (`learner.critic_advice = false`).
    fn q(
        critic: &crate::nets::Mlp,
        obs: &Tensor,
        action: &Tensor,
        advised: Option<&Tensor>,
    ) -> Tensor {
        let input = match advised {
            Some(advised) => Tensor::cat(&[obs, action, advised], -1),
            None => Tensor::cat(&[obs, action], -1),
        };
        critic.forward(&input).squeeze_dim(-1)
    }
}

impl Learner for CmaSaCc {
    /// Algorithm 2, lines 4-5: every robot's sample into the one memory. A sample waits for the
    /// same robot's next transition (which carries a^j_{t+1}) unless its episode ended or
    /// `next_advice = "max"`.
    fn observe(&mut self, step: &[Transition]) {
        for t in step {
            let r = t.robot as usize;
            if r >= self.pending.len() {
                self.core.stats.skipped_incomplete += 1;
                continue;
            }
            let sample = self.core.to_sample(t);
            if let Some(mut p) = self.pending[r].take() {
                if sample.is_some() && p.step.wrapping_add(1) == t.step && p.episode == t.episode {
                    p.sample.next_advised = t.advised_action;
                }
                self.core.store(&[p.sample]);
            }
            let Some(sample) = sample else { continue };
            let episode_ended = t.flags & flags::DONE != 0;
            if episode_ended || self.core.cfg.next_advice == NextAdvice::Max {
                self.core.store(&[sample]);
            } else {
                self.pending[r] = Some(Pending {
                    sample,
                    step: t.step,
                    episode: t.episode,
                });
            }
        }
    }

    /// Algorithm 2, lines 7-14.
    fn train_step(&mut self) -> Result<Option<Losses>, Diverged> {
        let Some(b) = self.core.sample() else {
            return Ok(None);
        };
        let gamma = self.core.cfg.gamma;
        let batch = self.core.cfg.batch as i64;

        // TD target, Eq. 10: Q' at s' for the target actor's action and every candidate a^j';
        // take the stored a^j_{t+1} where known, else the max over a^j' (Eq. 8).
        let y = tch::no_grad(|| {
            let a_next = self
                .core
                .target_action(&self.core.actor.target.forward(&b.next_obs));
            let alive: Tensor = 1.0 - &b.terminal;
            let unknown: Tensor = 1.0 - &b.next_advised_known;
            // Terminal rows need no a^j' (their bootstrap is masked out).
            let needs_max = (&alive * unknown).sum(Kind::Float).double_value(&[]) != 0.0;
            let critic_advice = self.core.cfg.critic_advice;
            let q_next = self.core.target_value(|target| {
                if !critic_advice {
                    Self::q(target, &b.next_obs, &a_next, None)
                } else if !needs_max {
                    // Fast path (most batches): every a^j_{t+1} is known.
                    Self::q(
                        target,
                        &b.next_obs,
                        &a_next,
                        Some(&one_hot(&b.next_advised)),
                    )
                } else {
                    let k = N_ACTIONS as i64;
                    let advice_all = one_hot(
                        &Tensor::arange(k, (Kind::Int64, self.core.device))
                            .repeat_interleave_self_int(batch, None, None),
                    )
                    .unsqueeze(0); // [1, 5B, 5], candidate-major
                    let q_all = Self::q(
                        target,
                        &b.next_obs.repeat([1, k, 1]),
                        &a_next.repeat([1, k, 1]),
                        Some(&advice_all),
                    )
                    .view([k, batch])
                    .transpose(0, 1)
                    .unsqueeze(0); // [1, B, 5]
                    let q_stored = q_all
                        .gather(-1, &b.next_advised.unsqueeze(-1), false)
                        .squeeze_dim(-1);
                    let q_max = q_all.amax([-1i64].as_slice(), false);
                    let unknown: Tensor = 1.0 - &b.next_advised_known;
                    &b.next_advised_known * q_stored + unknown * q_max
                }
            });
            &b.reward + gamma * alive * q_next
        });

        // Critic, Eq. 9.
        let advised = self.core.cfg.critic_advice.then(|| one_hot(&b.advised));
        let q = Self::q(
            &self.core.critic.online,
            &b.obs,
            &one_hot(&b.action),
            advised.as_ref(),
        );
        let critic_loss = (&q - &y).square().mean(Kind::Float);
        if !self.core.minimise(Which::Critic, &critic_loss)? {
            return Ok(None);
        }
        if !self.core.fit_critic2(
            |c| Self::q(c, &b.obs, &one_hot(&b.action), advised.as_ref()),
            &y,
        )? {
            return Ok(None);
        }

        // Actor: ascend Q(s, relax(pi(s)), a^j) with the updated critic.
        let logits = self.core.actor.online.forward(&b.obs);
        let relaxed = self.core.relax(&logits);
        let q_pi = Self::q(
            &self.core.critic.online.detached(),
            &b.obs,
            &relaxed,
            advised.as_ref(),
        );
        let mut actor_loss = self
            .core
            .with_entropy_bonus(-q_pi.mean(Kind::Float), &logits);
        let w = self.imitation_weight();
        if w > 0.0 {
            // Imitation of the advisor (deviation switch `learner.advice_imitation`).
            let logp = logits.log_softmax(-1, Kind::Float);
            let ce = -logp
                .gather(-1, &b.advised.unsqueeze(-1), false)
                .mean(Kind::Float);
            actor_loss += w * ce;
        }
        if !self.core.minimise(Which::Actor, &actor_loss)? {
            return Ok(None);
        }

        Ok(Some(self.core.finish_update(&critic_loss, &actor_loss, &q)))
    }

    delegate_to_core!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::UNKNOWN_ACTION;
    use shared::{Pose2, N_BEAMS};

    fn t(robot: u16, step: u32, episode: u32, advised: u8, flags: u8) -> Transition {
        Transition {
            robot,
            step,
            episode,
            obs: [0.1; OBS_DIM],
            next_obs: [0.2; OBS_DIM],
            action: 2,
            policy_action: 2,
            advised_action: advised,
            reward: step as f32,
            flags,
            pose: Pose2::default(),
            ranges_mm: [3500; N_BEAMS],
            policy_version: 0,
        }
    }

    fn next_advice(l: &CmaSaCc) -> Vec<(f32, u8)> {
        let r = &l.core.replay;
        (0..r.len())
            .map(|i| (r.get(i)[0].reward, r.get(i)[0].next_advised))
            .collect()
    }

    #[test]
    fn next_advised_action_comes_from_the_same_robots_next_step() {
        let cfg = LearnerConfig {
            hidden: vec![8],
            reward_scale: 1.0,
            ..Default::default()
        };
        let mut l = CmaSaCc::new(&cfg, 2, 1).unwrap();
        // Robot 1 interleaved with robot 0 must not disturb robot 0's pairing.
        l.observe(&[t(0, 0, 0, 1, 0), t(1, 0, 0, 4, 0)]);
        l.observe(&[t(0, 1, 0, 3, 0), t(1, 1, 0, 0, 0)]);
        assert_eq!(next_advice(&l), vec![(0.0, 3), (0.0, 0)]);
        // A gap (step 2 lost) leaves a^j' unknown; a done sample is stored at once.
        l.observe(&[t(0, 3, 0, 2, flags::DONE | flags::COLLISION)]);
        assert_eq!(
            next_advice(&l)[2..],
            [(1.0, UNKNOWN_ACTION), (3.0, UNKNOWN_ACTION)]
        );
        // A new episode does not pair with the last one; a non-finite sample flushes the pending one.
        l.observe(&[t(0, 4, 1, 2, 0)]);
        let mut bad = t(0, 5, 1, 1, 0);
        bad.obs[0] = f32::NAN;
        l.observe(&[bad]);
        assert_eq!(next_advice(&l)[4..], [(4.0, UNKNOWN_ACTION)]);
        assert_eq!(l.stats().skipped_nonfinite, 1);

        let cfg = LearnerConfig {
            next_advice: NextAdvice::Max,
            ..cfg
        };
        let mut l = CmaSaCc::new(&cfg, 1, 1).unwrap();
        l.observe(&[t(0, 0, 0, 1, 0)]);
        l.observe(&[t(0, 1, 0, 3, 0)]);
        assert_eq!(
            next_advice(&l),
            vec![(0.0, UNKNOWN_ACTION), (1.0, UNKNOWN_ACTION)]
        );
    }
}
