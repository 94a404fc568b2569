//! Independent DDPG: the plainest learner, a reference below the paper's methods. Every robot's
//! transition trains one shared actor and one shared critic as if it came from a single agent,
//! with nothing of the other robots and no advised action:
//!
//!   Q(s_t, a_t)                                          critic input: obs + one-hot action
//!   y_t = r_t + gamma (1 - terminal_t) Q'(s_{t+1}, pi'(s_{t+1}))
//!   L   = E[(Q(s_t, a_t) - y_t)^2]
//!   actor: maximise E[Q(s_t, relax(pi(s_t)))]
//!
//! It is CMA-SA&CC without its two additions (the advised action in the critic, advice-guided
//! exploration) and without the collision controller: its robots explore at random, as the
//! baselines' do. One replay slot holds one robot's transition.

use crate::learner::{Diverged, Learner, LearnerConfig, Losses};
use crate::learners::ddpg_core::{delegate_to_core, one_hot, Core, CoreSpec, Which};
use crate::learners::{LearnerInfo, Policies, RobotSetup};
use crate::nets::Mlp;
use shared::{Transition, N_ACTIONS, OBS_DIM};
use tch::{Kind, Tensor};

/// The registry entry: one shared policy, robots as the baselines', not in the paper's tables.
pub const INFO: LearnerInfo = LearnerInfo {
    name: "ddpg",
    label: "DDPG",
    build: |cfg, n, seed| Ok(Box::new(Ddpg::new(cfg, n, seed)?)),
    policies: Policies::Shared,
    robots: RobotSetup::BASELINE,
    paper: None,
};

pub struct Ddpg {
    core: Core,
}

impl Ddpg {
    pub fn new(cfg: &LearnerConfig, n_robots: usize, seed: u64) -> anyhow::Result<Self> {
        let spec = CoreSpec {
            info: &INFO,
            actor_heads: 1,
            critic_heads: 1,
            critic_inputs: OBS_DIM + N_ACTIONS,
            replay_width: 1,
        };
        Ok(Self {
            core: Core::new(cfg, n_robots, seed, spec)?,
        })
    }

    /// Q(s, a) for `[1, B, ...]` inputs -> `[1, B]`.
    fn q(critic: &Mlp, obs: &Tensor, action: &Tensor) -> Tensor {
        critic
            .forward(&Tensor::cat(&[obs, action], -1))
            .squeeze_dim(-1)
    }
}

impl Learner for Ddpg {
    /// Every robot's sample into the one memory, at once.
    fn observe(&mut self, step: &[Transition]) {
        for t in step {
            if let Some(sample) = self.core.to_sample(t) {
                self.core.store(&[sample]);
            }
        }
    }

    fn train_step(&mut self) -> Result<Option<Losses>, Diverged> {
        let Some(b) = self.core.sample() else {
            return Ok(None);
        };
        let gamma = self.core.cfg.gamma;
        let y = tch::no_grad(|| {
            let a_next = self
                .core
                .target_action(&self.core.actor.target.forward(&b.next_obs));
            let q_next = self
                .core
                .target_value(|target| Self::q(target, &b.next_obs, &a_next));
            &b.reward + gamma * (1.0 - &b.terminal) * q_next
        });

        let action = one_hot(&b.action);
        let q = Self::q(&self.core.critic.online, &b.obs, &action);
        let critic_loss = (&q - &y).square().mean(Kind::Float);
        if !self.core.minimise(Which::Critic, &critic_loss)? {
            return Ok(None);
        }
        if !self.core.fit_critic2(|c| Self::q(c, &b.obs, &action), &y)? {
            return Ok(None);
        }

        let logits = self.core.actor.online.forward(&b.obs);
        let q_pi = Self::q(
            &self.core.critic.online.detached(),
            &b.obs,
            &self.core.relax(&logits),
        );
        let actor_loss = self
            .core
            .with_entropy_bonus(-q_pi.mean(Kind::Float), &logits);
        if !self.core.minimise(Which::Actor, &actor_loss)? {
            return Ok(None);
        }

        Ok(Some(self.core.finish_update(&critic_loss, &actor_loss, &q)))
    }

    delegate_to_core!();
}
