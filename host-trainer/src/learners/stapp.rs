//! STAPP, the MADDPG-style baseline (Qie et al. [24], as described in the paper and
//! docs/paper-facts.md#baselines): every agent i has its own actor pi_i and its own critic, and the critic also
//! sees the other agents' actions (joint action learning, paper Sec. II-C, Eq. 2):
//!
//!   Q_i(s_i, a_i, a_{-i})      input: own observation + one-hot actions of all n agents
//!   y_i = r_i + gamma (1 - terminal_i) Q'_i(s'_i, pi'_1(s'_1), ..., pi'_n(s'_n))
//!   L   = mean_i E[(Q_i(s_i, a_1..a_n) - y_i)^2]
//!   actor i: maximise E[Q_i(s_i, a_1, .., relax(pi_i(s_i)), .., a_n)]   (others from memory)
//!
//! The critic input grows with the robot count (29 + 5 n), which is the cost CMA-SA&CC avoids
//! (paper Sec. III-B). The n actors and n critics are stacked heads of one [`Mlp`], so an update
//! costs one batched matmul per layer. Each robot gets its own policy (`PolicyHeader.target`).
//! No self-advice and no collision controller: `advised_action` is ignored.

use crate::learner::{Diverged, Learner, LearnerConfig, Losses};
use crate::learners::ddpg_core::{delegate_to_core, one_hot, Core, CoreSpec, JointSteps, Which};
use crate::learners::{LearnerInfo, PaperColumn, Policies, RobotSetup};
use crate::nets::Mlp;
use shared::{Transition, N_ACTIONS, OBS_DIM};
use tch::{Kind, Tensor};

/// The registry entry: a baseline of the paper, one policy per robot.
pub const INFO: LearnerInfo = LearnerInfo {
    name: "stapp",
    label: "STAPP",
    build: |cfg, n, seed| Ok(Box::new(Stapp::new(cfg, n, seed)?)),
    policies: Policies::PerRobot,
    robots: RobotSetup::BASELINE,
    paper: Some(PaperColumn {
        column: 2,
        short: "STAPP",
    }),
};

pub struct Stapp {
    core: Core,
    joint: JointSteps,
}

impl Stapp {
    pub fn new(cfg: &LearnerConfig, n_robots: usize, seed: u64) -> anyhow::Result<Self> {
        let inputs = OBS_DIM + N_ACTIONS * n_robots;
        let core = Core::new(
            cfg,
            n_robots,
            seed,
            CoreSpec {
                info: &INFO,
                actor_heads: n_robots,
                critic_heads: n_robots,
                critic_inputs: inputs,
                replay_width: n_robots,
            },
        )?;
        Ok(Self {
            core,
            joint: JointSteps::new(n_robots),
        })
    }

    /// Every head i sees the same joint action: `[n, B, 5]` -> `[n, B, 5n]`.
    fn joint(actions: &Tensor) -> Tensor {
        let s = actions.size(); // [n, B, 5]
        let flat = actions.permute([1, 0, 2]).reshape([s[1], s[0] * s[2]]); // [B, 5n]
        flat.unsqueeze(0).expand([s[0], s[1], s[0] * s[2]], false)
    }

    /// Q_i(s_i, joint_i): `[n, B]`.
    fn q(critic: &Mlp, obs: &Tensor, joint: &Tensor) -> Tensor {
        critic
            .forward(&Tensor::cat(&[obs, joint], -1))
            .squeeze_dim(-1)
    }
}

impl Learner for Stapp {
    /// Stores joint steps of all robots (see [`JointSteps`]).
    fn observe(&mut self, step: &[Transition]) {
        self.joint.observe(&mut self.core, step);
    }

    fn train_step(&mut self) -> Result<Option<Losses>, Diverged> {
        let Some(b) = self.core.sample() else {
            return Ok(None);
        };
        let gamma = self.core.cfg.gamma;
        let n = self.core.n_robots as i64;

        let y = tch::no_grad(|| {
            let a_next = self
                .core
                .target_action(&self.core.actor.target.forward(&b.next_obs)); // [n, B, 5]
            let joint_next = Self::joint(&a_next);
            let q_next = self
                .core
                .target_value(|target| Self::q(target, &b.next_obs, &joint_next));
            &b.reward + gamma * (1.0 - &b.terminal) * q_next
        });

        let actions = one_hot(&b.action); // [n, B, 5]
        let q = Self::q(&self.core.critic.online, &b.obs, &Self::joint(&actions));
        let critic_loss = (&q - &y).square().mean(Kind::Float);
        if !self.core.minimise(Which::Critic, &critic_loss)? {
            return Ok(None);
        }
        if !self
            .core
            .fit_critic2(|c| Self::q(c, &b.obs, &Self::joint(&actions)), &y)?
        {
            return Ok(None);
        }

        // Actor i: its own slot of the joint action replaced by its relaxed policy output.
        let logits = self.core.actor.online.forward(&b.obs);
        let relaxed = self.core.relax(&logits); // [n, B, 5]
        let bsz = relaxed.size()[1];
        let eye = Tensor::eye(n, (Kind::Float, self.core.device)).view([n, 1, n, 1]);
        let stored = actions.permute([1, 0, 2]).unsqueeze(0); // [1, B, n, 5]
        let own = relaxed.unsqueeze(2); // [n, B, 1, 5]
        let others: Tensor = 1.0 - &eye;
        let joint_pi = (stored * others + own * &eye).reshape([n, bsz, n * N_ACTIONS as i64]);
        let actor_loss = self.core.with_entropy_bonus(
            -Self::q(&self.core.critic.online.detached(), &b.obs, &joint_pi).mean(Kind::Float),
            &logits,
        );
        if !self.core.minimise(Which::Actor, &actor_loss)? {
            return Ok(None);
        }

        Ok(Some(self.core.finish_update(&critic_loss, &actor_loss, &q)))
    }

    delegate_to_core!();
}
