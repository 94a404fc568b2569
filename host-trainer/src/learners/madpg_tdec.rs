//! MADPG-TDEC, the value-decomposition baseline (Sun et al. [25], as described in the paper and
//! docs/paper-facts.md#baselines): DDPG where the team reward is decomposed into per-agent values that are
//! summed to fit it,
//!
//!   r_team = sum_i r_i + w * sum_i collision_i * penalty       (docs/paper-facts.md#reward: w = 0.5)
//!   Q_team(s, a) = sum_i Q(s_i, a_i)
//!   y = r_team + gamma * sum_i (1 - terminal_i) Q'(s'_i, pi'(s'_i))
//!   L = E[(Q_team(s, a) - y)^2]
//!   actor: maximise E[sum_i Q(s_i, relax(pi(s_i)))]
//!
//! Actor and per-agent value function share their parameters across agents (one network each,
//! applied to every agent's own observation), so the policy the robots run is one shared policy
//! like CMA-SA&CC's and the networks are the same size. The critic sees no advised action: this
//! baseline uses neither self-advice nor the collision controller (the robots' config turns them
//! off; the learner ignores `advised_action`). One replay slot holds one joint step of all robots.

use crate::learner::{Diverged, Learner, LearnerConfig, Losses};
use crate::learners::ddpg_core::{delegate_to_core, one_hot, Core, CoreSpec, JointSteps, Which};
use crate::learners::{LearnerInfo, PaperColumn, Policies, RobotSetup};
use crate::nets::Mlp;
use shared::{Transition, N_ACTIONS, OBS_DIM};
use tch::{Kind, Tensor};

/// The registry entry: a baseline of the paper, one shared policy.
pub const INFO: LearnerInfo = LearnerInfo {
    name: "madpg-tdec",
    label: "MADPG-TDEC",
    build: |cfg, n, seed| Ok(Box::new(MadpgTdec::new(cfg, n, seed)?)),
    policies: Policies::Shared,
    robots: RobotSetup::BASELINE,
    paper: Some(PaperColumn {
        column: 1,
        short: "MADPG",
    }),
};

pub struct MadpgTdec {
    core: Core,
    joint: JointSteps,
}

impl MadpgTdec {
    /// Per-agent value input: own observation and own one-hot action.
    const CRITIC_INPUTS: usize = OBS_DIM + N_ACTIONS;

    pub fn new(cfg: &LearnerConfig, n_robots: usize, seed: u64) -> anyhow::Result<Self> {
        let core = Core::new(
            cfg,
            n_robots,
            seed,
            CoreSpec {
                info: &INFO,
                actor_heads: 1,
                critic_heads: 1,
                critic_inputs: Self::CRITIC_INPUTS,
                replay_width: n_robots,
            },
        )?;
        Ok(Self {
            core,
            joint: JointSteps::new(n_robots),
        })
    }

    /// The shared network applied to every agent: `[n, B, in]` -> `[n, B, out]`.
    fn shared(net: &Mlp, x: &Tensor) -> Tensor {
        let s = x.size();
        net.forward(&x.reshape([1, s[0] * s[1], s[2]]))
            .reshape([s[0], s[1], -1])
    }

    /// Per-agent values Q(s_i, a_i): `[n, B]`.
    fn q_i(critic: &Mlp, obs: &Tensor, action: &Tensor) -> Tensor {
        Self::shared(critic, &Tensor::cat(&[obs, action], -1)).squeeze_dim(-1)
    }
}

impl Learner for MadpgTdec {
    /// Stores joint steps of all robots (see [`JointSteps`]).
    fn observe(&mut self, step: &[Transition]) {
        self.joint.observe(&mut self.core, step);
    }

    fn train_step(&mut self) -> Result<Option<Losses>, Diverged> {
        let Some(b) = self.core.sample() else {
            return Ok(None);
        };
        let cfg = &self.core.cfg;
        let gamma = cfg.gamma;
        // Team reward (docs/paper-facts.md#reward); the penalty is scaled like the rewards are.
        let penalty = cfg.team_collision_weight * cfg.collision_penalty * cfg.reward_scale;
        let r_team = b.reward.sum_dim_intlist(0, false, Kind::Float)
            + b.collided.sum_dim_intlist(0, false, Kind::Float) * penalty; // [B]

        let y = tch::no_grad(|| {
            let a_next = self
                .core
                .target_action(&Self::shared(&self.core.actor.target, &b.next_obs));
            let alive: Tensor = 1.0 - &b.terminal;
            // Summed over agents per critic, then the smaller (with `twin_critics`).
            let q_next = self.core.target_value(|target| {
                (&alive * Self::q_i(target, &b.next_obs, &a_next)).sum_dim_intlist(
                    0,
                    false,
                    Kind::Float,
                )
            });
            &r_team + gamma * q_next
        });

        // Summed per-agent values fit the team return.
        let q = Self::q_i(&self.core.critic.online, &b.obs, &one_hot(&b.action));
        let q_team = q.sum_dim_intlist(0, false, Kind::Float);
        let critic_loss = (&q_team - &y).square().mean(Kind::Float);
        if !self.core.minimise(Which::Critic, &critic_loss)? {
            return Ok(None);
        }
        if !self.core.fit_critic2(
            |c| Self::q_i(c, &b.obs, &one_hot(&b.action)).sum_dim_intlist(0, false, Kind::Float),
            &y,
        )? {
            return Ok(None);
        }

        let logits = Self::shared(&self.core.actor.online, &b.obs);
        let relaxed = self.core.relax(&logits);
        let q_pi = Self::q_i(&self.core.critic.online.detached(), &b.obs, &relaxed);
        let actor_loss = self.core.with_entropy_bonus(
            -q_pi
                .sum_dim_intlist(0, false, Kind::Float)
                .mean(Kind::Float),
            &logits,
        );
        if !self.core.minimise(Which::Actor, &actor_loss)? {
            return Ok(None);
        }

        Ok(Some(self.core.finish_update(&critic_loss, &actor_loss, &q)))
    }

    delegate_to_core!();
}
