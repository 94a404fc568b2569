//! The learner contract of the cloud (paper Algorithm 2, lines 4-14) and its configuration.
//!
//! The run loop owns the robots' traffic; a [`Learner`] owns everything that learns: the replay
//! memory, actor and critic networks with their target copies, the optimiser state and the
//! guards against bad data. The learners implement it, one file each under `learners/`, and are
//! listed in one registry, [`crate::learners::LEARNERS`]: CMA-SA&CC (the paper), MADPG-TDEC
//! (Sun et al. [25]), STAPP (Qie et al. [24]); see the registry for the rest.
//!
//! All learners are off-policy: robots explore (advice-guided exploration runs in agent-core) and
//! send the action they executed; the learner trains on those stored actions. See
//! `docs/learners.md` for the maths as implemented and every deviation from the paper.

use crate::learners::LearnerInfo;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Losses of one gradient update (means over the minibatch, before the optimiser step).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Losses {
    /// Critic loss (paper Eq. 9): mean squared TD error.
    pub critic: f32,
    /// Actor loss: minus the mean critic value of the actor's (relaxed) action.
    pub actor: f32,
    /// Mean Q(s, a, ...) of the stored actions in the batch (a health signal).
    pub q_mean: f32,
}

/// Counters a run reports (metrics, summary.json).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LearnerStats {
    /// Gradient updates applied (non-finite ones are not counted here).
    pub updates: u64,
    /// Transitions refused because a float in them was NaN or infinite.
    pub skipped_nonfinite: u64,
    /// Updates skipped because the loss or a gradient was NaN or infinite.
    pub skipped_nonfinite_loss: u64,
    /// Joint steps refused by the multi-agent baselines because a robot's transition was missing.
    pub skipped_incomplete: u64,
    /// Samples in the replay memory (joint samples for the baselines).
    pub replay_len: u64,
    /// Soft target updates done (Algorithm 2, lines 9-14).
    pub target_updates: u64,
}

/// One dense layer of the actor (the one float layer type, owned; the quantiser reads its `view()`).
pub use shared::quant::ActorLayer;

/// `train_step` stops training after too many consecutive non-finite losses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "learner {learner} diverged: {consecutive} consecutive updates had a non-finite loss or gradient \
     (limit learner.divergence_limit = {limit}) after {updates} good updates; \
     lower learner.lr, learner.reward_scale or set learner.max_grad_norm"
)]
pub struct Diverged {
    pub learner: &'static str,
    pub consecutive: u32,
    pub limit: u32,
    pub updates: u64,
}

/// A learner of the cloud. Robots are indexed by their id, `0..n_robots`.
pub trait Learner {
    /// What this learner is (its registry entry): name, label, policy targets.
    fn info(&self) -> &'static LearnerInfo;
    /// The registered name (`learner.algorithm`), e.g. `"cma-sa-cc"`.
    fn name(&self) -> &'static str {
        self.info().name
    }
    /// One environment step of every robot (index = robot id), already validated by the run loop
    /// (`Transition::validate`). Samples with a non-finite float are counted and dropped.
    fn observe(&mut self, step: &[shared::Transition]);
    /// One gradient update from the replay memory (Algorithm 2, lines 7-14).
    /// `Ok(None)` while the memory holds fewer samples than a batch, or when this update was skipped
    /// because its loss was not finite (counted in [`LearnerStats::skipped_nonfinite_loss`]);
    /// `Err(Diverged)` once `divergence_limit` consecutive updates were non-finite: stop the run.
    fn train_step(&mut self) -> Result<Option<Losses>, Diverged>;
    /// Float actor weights of robot `robot` (shared policy: the same for all robots; per-robot
    /// policies, [`crate::learners::Policies::PerRobot`]: a `robot` beyond the last gets the last robot's actor).
    /// Weights row-major `[out][in]`; ReLU between layers, none after the last (5 logits).
    fn actor_layers(&self, robot: usize) -> Vec<ActorLayer>;
    /// Greedy actions (argmax of the float actor) of robot `robot` for a few observations
    /// (evaluation and tests; robots run the quantised copy instead).
    fn act(&self, robot: usize, obs: &[[f32; shared::OBS_DIM]]) -> Vec<u8>;
    /// Writes networks, target networks, optimiser state, counters and RNG state into `dir`,
    /// atomically (a temporary directory renamed into place).
    fn save(&self, dir: &Path) -> anyhow::Result<()>;
    /// Reads what `save` wrote; fails (and changes nothing) when the checkpoint is of another
    /// learner, robot count or network shape.
    fn load(&mut self, dir: &Path) -> anyhow::Result<()>;
    fn stats(&self) -> LearnerStats;
}

/// Which learner a run trains: the name of a registered learner ([`crate::learners::LEARNERS`]).
/// A config naming another is refused with the registered names, as an unknown enum variant is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Algorithm(&'static str);

impl Algorithm {
    /// The registered learner `name`.
    pub fn named(name: &str) -> anyhow::Result<Self> {
        crate::learners::find(name)
            .map(|l| Self(l.name))
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "learner {name:?}: not a registered learner; registered: {}",
                    crate::learners::names().join(", ")
                )
            })
    }

    pub fn name(self) -> &'static str {
        self.0
    }

    /// Its registry entry.
    pub fn info(self) -> &'static LearnerInfo {
        crate::learners::find(self.0).expect("an Algorithm holds a registered name")
    }
}

impl Default for Algorithm {
    /// The paper's CMA-SA&CC (Sec. III-B, Eq. 6-10, Algorithm 2).
    fn default() -> Self {
        Self(crate::learners::cma_sa_cc::INFO.name)
    }
}

impl Serialize for Algorithm {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.0)
    }
}

impl<'de> Deserialize<'de> for Algorithm {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        crate::learners::find(&name)
            .map(|l| Self(l.name))
            .ok_or_else(|| serde::de::Error::unknown_variant(&name, crate::learners::names()))
    }
}

/// How the actor's logits become the action the critic scores in the actor loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorRelaxation {
    /// softmax(logits): deterministic, lowest variance (default; see docs/learners.md).
    #[default]
    Softmax,
    /// Gumbel-softmax sample at `gumbel_temperature` (as MADDPG does for discrete actions).
    GumbelSoftmax,
}

/// Which next action the TD target (Eq. 10) feeds to the target critic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetAction {
    /// one_hot(argmax pi'(s')): the action the robot's deterministic policy would execute (default).
    #[default]
    Argmax,
    /// softmax(pi'(s')).
    Softmax,
}

/// The advised action a^j' at s' in CMA-SA&CC's TD target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NextAdvice {
    /// The advised action the robot sent with its next transition (same robot, step + 1, same
    /// episode); falls back to `max` when that transition never came (default).
    #[default]
    Stored,
    /// max over a^j' of Q'(s', pi'(s'), a^j'), the literal reading of paper Eq. 8.
    Max,
}

/// Every hyperparameter of the learners, with its default and where the number comes from.
/// This is the `[learner]` section of an experiment TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    pub algorithm: Algorithm,
    /// Hidden layer widths of actor and critic. Paper Sec. V: two hidden layers of 512.
    pub hidden: Vec<usize>,
    /// Adam learning rate of actor and critic. Paper Sec. V: 0.001.
    pub lr: f64,
    /// Discount factor gamma (Eq. 7, 10). Authors' code: 0.99.
    pub gamma: f64,
    /// Minibatch size (Algorithm 2, line 7). Authors' code: 96.
    pub batch: usize,
    /// Replay memory capacity in samples (joint samples for the baselines). Authors' code: 100000.
    pub memory: usize,
    /// Soft target update rate tau (Algorithm 2, lines 11, 13). Authors' code: 0.1.
    pub tau: f64,
    /// Soft target update every kappa updates (Algorithm 2, line 9). Authors' code: 2000; default
    /// 250 so targets track within a 15-minute run (deviation, see docs/learners.md).
    pub kappa: u64,
    /// Gradient updates per environment step (the run loop calls `train_step` this often).
    pub updates_per_step: u32,
    /// Rewards are multiplied by this before training. Code rewards reach +-1000 per step, which
    /// puts Q near 1e4-1e5; 0.01 keeps it near 10-100 (deviation; 1.0 = the code's scale).
    pub reward_scale: f64,
    /// A 500-step timeout is not a terminal state: bootstrap through it (standard RL practice; the
    /// authors' code treats every `done` as terminal, which is `false` here).
    pub bootstrap_timeouts: bool,
    pub actor_relaxation: ActorRelaxation,
    /// Temperature of the Gumbel-softmax relaxation.
    pub gumbel_temperature: f64,
    pub target_action: TargetAction,
    /// CMA-SA&CC only.
    pub next_advice: NextAdvice,
    /// CMA-SA&CC only: the advised action a^j is an input of the critic, Q(s, a, a^j) (Eq. 6, the
    /// paper). `false` is the ablation "without the advised action in the critic": Q(s, a), input
    /// 34 instead of 39, an ordinary shared-memory DDPG critic.
    pub critic_advice: bool,
    /// Weight of an entropy bonus on the actor's softmax in the actor loss,
    /// `loss -= actor_entropy * mean H(softmax(pi(s)))` (all learners; 0 = off, as in the paper).
    /// Deviation switch for the 512 x 512 actor that collapses onto one action for every state
    /// (docs/experiments.md): a small bonus keeps its gradient alive.
    pub actor_entropy: f64,
    /// CMA-SA&CC only: weight of an imitation term on the advised action in the actor loss,
    /// `loss += w * CE(pi(s), a^j)`, with `w = advice_imitation * 0.5^(updates / halflife)`
    /// (0 = off, the paper). Deviation switch: in a 15-minute budget (~1/40 of the paper's
    /// samples) the advisor's knowledge reaches the actor faster through this term than through
    /// the critic alone (measured in docs/experiments.md).
    pub advice_imitation: f64,
    /// Half-life of the imitation weight in updates (0 = constant weight).
    pub advice_imitation_halflife: u64,
    /// Clip the global gradient norm of each network to this (0 = off, as in the paper).
    pub max_grad_norm: f64,
    /// Two critics, each fitted to the same TD target built from the smaller of their two target
    /// values (clipped double-Q, Fujimoto et al. 2018, "TD3"); the actor ascends the first.
    /// Deviation switch against critic overestimation (paper: one critic, `false`): a late
    /// collapse of an Env1 run went with its Q estimate rising to ~7x that of the healthy runs
    /// (docs/experiments.md). Costs a second critic update per step.
    pub twin_critics: bool,
    /// Adam beta1, beta2, epsilon (PyTorch defaults, which the authors' code used).
    pub adam_betas: (f64, f64),
    pub adam_eps: f64,
    /// MADPG-TDEC team reward: own + others + `team_collision_weight` * each collision penalty
    /// (docs/paper-facts.md#reward).
    pub team_collision_weight: f64,
    /// Collision penalty of the reward (docs/paper-facts.md#reward: -1000), used for the team reward.
    pub collision_penalty: f64,
    /// Stop with [`Diverged`] after this many consecutive non-finite updates.
    pub divergence_limit: u32,
    /// Save the replay memory with each checkpoint (about 25 MB at 100000 samples), so a resumed
    /// run trains on the same memory instead of refilling it.
    pub checkpoint_replay: bool,
    /// libtorch intra-op threads (1 keeps runs bit-reproducible and leaves cores to the sim).
    pub threads: usize,
    /// `"cpu"` or `"cuda"` (`"cuda:N"`).
    pub device: String,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::default(),
            hidden: vec![512, 512],
            lr: 0.001,
            gamma: 0.99,
            batch: 96,
            memory: 100_000,
            tau: 0.1,
            kappa: 250,
            updates_per_step: 1,
            reward_scale: 0.01,
            bootstrap_timeouts: true,
            actor_relaxation: ActorRelaxation::Softmax,
            gumbel_temperature: 1.0,
            target_action: TargetAction::Argmax,
            next_advice: NextAdvice::Stored,
            critic_advice: true,
            actor_entropy: 0.0,
            advice_imitation: 0.0,
            advice_imitation_halflife: 0,
            max_grad_norm: 0.0,
            twin_critics: false,
            adam_betas: (0.9, 0.999),
            adam_eps: 1e-8,
            team_collision_weight: 0.5,
            collision_penalty: -1000.0,
            divergence_limit: 100,
            checkpoint_replay: true,
            threads: 1,
            device: "cpu".into(),
        }
    }
}

impl LearnerConfig {
    /// Checks ranges serde cannot; the error names the field and what is accepted.
    pub fn validate(&self) -> anyhow::Result<()> {
        use anyhow::bail;
        if self.hidden.is_empty() || self.hidden.len() + 1 > shared::MAX_LAYERS {
            bail!(
                "learner.hidden: {} hidden layers given; 1 to {} accepted (the robot runs at most {} layers)",
                self.hidden.len(),
                shared::MAX_LAYERS - 1,
                shared::MAX_LAYERS
            );
        }
        if self.hidden.iter().any(|&h| h == 0 || h > 4096) {
            bail!(
                "learner.hidden: widths {:?}; each must be in 1..=4096",
                self.hidden
            );
        }
        let pos = |name: &str, v: f64| -> anyhow::Result<()> {
            if !(v.is_finite() && v > 0.0) {
                bail!("learner.{name} = {v}; a finite number > 0 is accepted");
            }
            Ok(())
        };
        pos("lr", self.lr)?;
        pos("reward_scale", self.reward_scale)?;
        pos("gumbel_temperature", self.gumbel_temperature)?;
        pos("adam_eps", self.adam_eps)?;
        if !(0.0..1.0).contains(&self.gamma) {
            bail!("learner.gamma = {}; 0 <= gamma < 1 is accepted", self.gamma);
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            bail!("learner.tau = {}; 0 < tau <= 1 is accepted", self.tau);
        }
        let (b1, b2) = self.adam_betas;
        if !((0.0..1.0).contains(&b1) && (0.0..1.0).contains(&b2)) {
            bail!("learner.adam_betas = ({b1}, {b2}); each in [0, 1) is accepted");
        }
        if self.batch == 0 || self.memory < self.batch {
            bail!(
                "learner.batch = {}, learner.memory = {}; 1 <= batch <= memory is accepted",
                self.batch,
                self.memory
            );
        }
        if self.kappa == 0 {
            bail!("learner.kappa = 0; soft target update every kappa >= 1 updates");
        }
        if !(self.max_grad_norm.is_finite() && self.max_grad_norm >= 0.0) {
            bail!(
                "learner.max_grad_norm = {}; >= 0 accepted (0 = off)",
                self.max_grad_norm
            );
        }
        if !(self.advice_imitation.is_finite() && self.advice_imitation >= 0.0) {
            bail!(
                "learner.advice_imitation = {}; a finite number >= 0 accepted (0 = off)",
                self.advice_imitation
            );
        }
        if !(self.actor_entropy.is_finite() && self.actor_entropy >= 0.0) {
            bail!(
                "learner.actor_entropy = {}; a finite number >= 0 accepted (0 = off)",
                self.actor_entropy
            );
        }
        if !(self.team_collision_weight.is_finite() && self.collision_penalty.is_finite()) {
            bail!("learner.team_collision_weight / collision_penalty must be finite");
        }
        if self.divergence_limit == 0 {
            bail!("learner.divergence_limit = 0; >= 1 accepted");
        }
        if self.threads == 0 {
            bail!("learner.threads = 0; >= 1 accepted");
        }
        self.tch_device()?;
        Ok(())
    }

    /// The libtorch device named by `device`.
    pub fn tch_device(&self) -> anyhow::Result<tch::Device> {
        let d = self.device.trim();
        if d == "cpu" {
            return Ok(tch::Device::Cpu);
        }
        let idx = if d == "cuda" {
            Some(0)
        } else {
            d.strip_prefix("cuda:")
                .and_then(|n| n.parse::<usize>().ok())
        };
        match idx {
            Some(i) if tch::Cuda::is_available() && (i as i64) < tch::Cuda::device_count() => {
                Ok(tch::Device::Cuda(i))
            }
            Some(_) => anyhow::bail!(
                "learner.device = {:?}: libtorch sees no such CUDA device ({} available); use \"cpu\"",
                self.device,
                tch::Cuda::device_count()
            ),
            None => anyhow::bail!(
                "learner.device = {:?}; \"cpu\", \"cuda\" or \"cuda:N\" accepted",
                self.device
            ),
        }
    }
}

/// Builds the configured learner for `n_robots` robots. `seed` drives every random choice of the
/// learner (initial weights, minibatch sampling, Gumbel noise): same seed and inputs, same losses.
pub fn make_learner(
    cfg: &LearnerConfig,
    n_robots: usize,
    seed: u64,
) -> anyhow::Result<Box<dyn Learner>> {
    cfg.validate()?;
    if n_robots == 0 || n_robots > 64 {
        anyhow::bail!("robots: {n_robots} robots; 1 to 64 accepted by the learners");
    }
    tch::set_num_threads(cfg.threads as i32);
    (cfg.algorithm.info().build)(cfg, n_robots, seed)
}
