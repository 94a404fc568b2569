//! The DDPG machinery the learners share (paper Sec. II-D and Algorithm 2), so each
//! algorithm file holds only its own maths: how it builds critic inputs, targets and losses.
//!
//! Here: online/target network pairs with their Adam optimisers, the soft target update every
//! kappa updates (Algorithm 2, lines 9-14), the relaxation of the actor's discrete action, the
//! guards against non-finite data and atomic checkpoints.

use crate::adam::Adam;
use crate::learner::{
    ActorLayer, ActorRelaxation, Diverged, LearnerConfig, LearnerStats, Losses, TargetAction,
};
use crate::learners::LearnerInfo;
use crate::nets::Mlp;
use crate::replay::{Batch, Replay, Sample, UNKNOWN_ACTION};
use crate::rng::Rng;
use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use shared::{flags, Transition, N_ACTIONS, OBS_DIM};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

/// The [`Learner`](crate::learner::Learner) methods every learner forwards to its `core: Core`
/// (registry entry, actor weights, greedy actions, checkpoints, counters): invoked inside each
/// `impl Learner`, so that each algorithm file holds only its own maths.
macro_rules! delegate_to_core {
    () => {
        fn info(&self) -> &'static crate::learners::LearnerInfo {
            self.core.info
        }

        /// Shared networks have one head: `Core` maps every robot to head 0.
        fn actor_layers(&self, robot: usize) -> Vec<crate::learner::ActorLayer> {
            self.core.actor_layers(robot)
        }

        fn act(&self, robot: usize, obs: &[[f32; shared::OBS_DIM]]) -> Vec<u8> {
            self.core.act(robot, obs)
        }

        fn save(&self, dir: &std::path::Path) -> anyhow::Result<()> {
            self.core.save(dir)
        }

        fn load(&mut self, dir: &std::path::Path) -> anyhow::Result<()> {
            self.core.load(dir)
        }

        fn stats(&self) -> crate::learner::LearnerStats {
            self.core.stats
        }
    };
}
pub(crate) use delegate_to_core;

/// A trained network, its target copy and its optimiser.
#[derive(Debug)]
pub struct Net {
    pub online: Mlp,
    pub target: Mlp,
    pub adam: Adam,
}

impl Net {
    pub fn new(
        heads: usize,
        sizes: &[usize],
        cfg: &LearnerConfig,
        rng: &mut Rng,
        dev: Device,
    ) -> Self {
        let online = Mlp::new(heads, sizes, rng, dev);
        let target = online.frozen_copy();
        let adam = Adam::new(
            &online.params(),
            cfg.lr,
            cfg.adam_betas,
            cfg.adam_eps,
            cfg.max_grad_norm,
        );
        Self {
            online,
            target,
            adam,
        }
    }

    /// One optimiser step on `loss`. `false` (nothing changed) when the loss or a gradient is
    /// not finite.
    fn minimise(&mut self, loss: &Tensor) -> bool {
        if !loss.double_value(&[]).is_finite() {
            return false;
        }
        let mut params = self.online.params();
        Adam::zero_grad(&mut params);
        loss.backward();
        self.adam.step(&mut params).is_ok()
    }
}

/// Which network an optimiser step is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    Actor,
    Critic,
    /// The second critic of `learner.twin_critics` (a no-op without it).
    Critic2,
}

/// Counters and RNG state saved with a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Meta {
    learner: String,
    n_robots: usize,
    actor_sizes: Vec<usize>,
    actor_heads: usize,
    critic_sizes: Vec<usize>,
    critic_heads: usize,
    stats: LearnerStats,
    consecutive_bad: u32,
    rng_state: u64,
    adam_actor_t: u64,
    adam_critic_t: u64,
    /// The second critic's Adam step count (`learner.twin_critics`; absent without it).
    #[serde(default)]
    adam_critic2_t: Option<u64>,
    config: LearnerConfig,
}

/// The shape of a learner's networks and memory: what [`Core::new`] needs from the algorithm
/// besides the run's config, robot count and seed.
#[derive(Debug, Clone, Copy)]
pub struct CoreSpec {
    /// The learner's registry entry (its name labels checkpoints and divergence errors).
    pub info: &'static LearnerInfo,
    /// Actor heads: 1 for one shared actor, n for one per robot.
    pub actor_heads: usize,
    /// Critic heads: 1 for one shared critic, n for one per robot.
    pub critic_heads: usize,
    /// Width of the critic's input (observation, actions, whatever else the algorithm feeds it).
    pub critic_inputs: usize,
    /// Samples per replay slot: 1, or n for joint steps of all robots.
    pub replay_width: usize,
}

/// Everything a learner owns besides its algorithm.
#[derive(Debug)]
pub struct Core {
    pub info: &'static LearnerInfo,
    pub cfg: LearnerConfig,
    pub device: Device,
    pub n_robots: usize,
    pub rng: Rng,
    pub replay: Replay,
    pub actor: Net,
    pub critic: Net,
    /// The second critic (`learner.twin_critics`), same shape as `critic`.
    pub critic2: Option<Net>,
    pub stats: LearnerStats,
    /// Consecutive non-finite updates (reset by a good one).
    consecutive_bad: u32,
}

impl Core {
    /// Networks, optimisers and memory of the shape `spec` for `n_robots` robots; every random
    /// draw comes from `seed`.
    pub fn new(
        cfg: &LearnerConfig,
        n_robots: usize,
        seed: u64,
        spec: CoreSpec,
    ) -> anyhow::Result<Self> {
        let CoreSpec {
            info,
            actor_heads,
            critic_heads,
            critic_inputs,
            replay_width,
        } = spec;
        cfg.validate()?;
        let device = cfg.tch_device()?;
        let mut rng = Rng::new(seed);
        let sizes = |i: usize, o: usize| {
            let mut v = vec![i];
            v.extend(&cfg.hidden);
            v.push(o);
            v
        };
        let actor = Net::new(
            actor_heads,
            &sizes(OBS_DIM, N_ACTIONS),
            cfg,
            &mut rng,
            device,
        );
        let critic = Net::new(
            critic_heads,
            &sizes(critic_inputs, 1),
            cfg,
            &mut rng,
            device,
        );
        // Drawn after the others, so runs without it initialise exactly as before.
        let critic2 = cfg.twin_critics.then(|| {
            Net::new(
                critic_heads,
                &sizes(critic_inputs, 1),
                cfg,
                &mut rng,
                device,
            )
        });
        Ok(Self {
            info,
            cfg: cfg.clone(),
            device,
            n_robots,
            rng,
            replay: Replay::new(cfg.memory, replay_width),
            actor,
            critic,
            critic2,
            stats: LearnerStats::default(),
            consecutive_bad: 0,
        })
    }

    /// Converts a robot's transition into a replay sample, or `None` (counted) when a float in it
    /// is NaN or infinite (never trained on).
    pub fn to_sample(&mut self, t: &Transition) -> Option<Sample> {
        let finite = t.obs.iter().chain(&t.next_obs).all(|v| v.is_finite()) && t.reward.is_finite();
        let reward = (t.reward as f64 * self.cfg.reward_scale) as f32;
        if !finite || !reward.is_finite() || (t.action as usize) >= N_ACTIONS {
            self.stats.skipped_nonfinite += 1;
            return None;
        }
        let done = t.flags & flags::DONE != 0;
        let timeout_only = t.flags & flags::TIMEOUT != 0 && t.flags & flags::COLLISION == 0;
        let terminal = done && !(self.cfg.bootstrap_timeouts && timeout_only);
        let advised = if (t.advised_action as usize) < N_ACTIONS {
            t.advised_action
        } else {
            0
        };
        Some(Sample {
            obs: t.obs,
            next_obs: t.next_obs,
            action: t.action,
            advised,
            next_advised: UNKNOWN_ACTION,
            reward,
            terminal: terminal as u8 as f32,
            collided: (t.flags & flags::COLLISION != 0) as u8 as f32,
        })
    }

    /// Stores one slot and updates `replay_len`.
    pub fn store(&mut self, joint: &[Sample]) {
        self.replay.push(joint);
        self.stats.replay_len = self.replay.len() as u64;
    }

    /// A minibatch (Algorithm 2, line 7), or `None` while the memory is below a batch.
    pub fn sample(&mut self) -> Option<Batch> {
        self.replay
            .sample(&mut self.rng, self.cfg.batch, self.device)
    }

    /// One optimiser step of `which` on `loss`. `Ok(false)`: the loss or a gradient was not
    /// finite, the update is skipped and counted; `Err` once `divergence_limit` updates in a row
    /// were skipped.
    pub fn minimise(&mut self, which: Which, loss: &Tensor) -> Result<bool, Diverged> {
        let ok = match which {
            Which::Actor => self.actor.minimise(loss),
            Which::Critic => self.critic.minimise(loss),
            Which::Critic2 => self.critic2.as_mut().is_none_or(|c| c.minimise(loss)),
        };
        if ok {
            return Ok(true);
        }
        self.stats.skipped_nonfinite_loss += 1;
        self.consecutive_bad += 1;
        if self.consecutive_bad >= self.cfg.divergence_limit {
            return Err(Diverged {
                learner: self.info.name,
                consecutive: self.consecutive_bad,
                limit: self.cfg.divergence_limit,
                updates: self.stats.updates,
            });
        }
        Ok(false)
    }

    /// A TD target's bootstrap value: `value(target critic)`, or with `learner.twin_critics` the
    /// element-wise smaller of the two target critics' (clipped double-Q).
    pub fn target_value(&self, value: impl Fn(&Mlp) -> Tensor) -> Tensor {
        let v = value(&self.critic.target);
        match &self.critic2 {
            Some(c2) => v.minimum(&value(&c2.target)),
            None => v,
        }
    }

    /// With `learner.twin_critics`, one optimiser step of the second critic on
    /// `E[(fit(critic2) - y)^2]`, the loss the first critic just took; nothing without it.
    /// `Ok(false)` as in [`Core::minimise`].
    pub fn fit_critic2(
        &mut self,
        fit: impl Fn(&Mlp) -> Tensor,
        y: &Tensor,
    ) -> Result<bool, Diverged> {
        let Some(c2) = &self.critic2 else {
            return Ok(true);
        };
        let loss = (fit(&c2.online) - y).square().mean(Kind::Float);
        self.minimise(Which::Critic2, &loss)
    }

    /// Ends a good update: counts it and, every kappa updates, moves the targets toward the
    /// online networks (Algorithm 2, lines 9-14). Returns the update's losses (`q`: the batch's
    /// Q of the stored actions).
    pub fn finish_update(
        &mut self,
        critic_loss: &Tensor,
        actor_loss: &Tensor,
        q: &Tensor,
    ) -> Losses {
        self.consecutive_bad = 0;
        self.stats.updates += 1;
        if self.stats.updates.is_multiple_of(self.cfg.kappa) {
            self.critic
                .target
                .soft_update_from(&self.critic.online, self.cfg.tau);
            if let Some(c2) = &mut self.critic2 {
                c2.target.soft_update_from(&c2.online, self.cfg.tau);
            }
            self.actor
                .target
                .soft_update_from(&self.actor.online, self.cfg.tau);
            self.stats.target_updates += 1;
        }
        Losses {
            critic: critic_loss.double_value(&[]) as f32,
            actor: actor_loss.double_value(&[]) as f32,
            q_mean: q.mean(Kind::Float).double_value(&[]) as f32,
        }
    }

    /// The actor's action as the critic sees it in the actor loss: softmax(logits), or a
    /// Gumbel-softmax sample (noise from the learner's own RNG).
    pub fn relax(&mut self, logits: &Tensor) -> Tensor {
        match self.cfg.actor_relaxation {
            ActorRelaxation::Softmax => logits.softmax(-1, Kind::Float),
            ActorRelaxation::GumbelSoftmax => {
                let n = logits.numel();
                let g: Vec<f32> = (0..n).map(|_| self.rng.gumbel()).collect();
                let g = Tensor::from_slice(&g)
                    .view(logits.size().as_slice())
                    .to_device(self.device);
                ((logits + g) / self.cfg.gumbel_temperature).softmax(-1, Kind::Float)
            }
        }
    }

    /// The actor loss of a learner plus the configured entropy bonus on `logits`
    /// (`learner.actor_entropy`; nothing is added when it is 0).
    pub fn with_entropy_bonus(&self, actor_loss: Tensor, logits: &Tensor) -> Tensor {
        if self.cfg.actor_entropy == 0.0 {
            return actor_loss;
        }
        let logp = logits.log_softmax(-1, Kind::Float);
        let entropy = -(logp.exp() * &logp).sum_dim_intlist([-1i64].as_slice(), false, Kind::Float);
        actor_loss - self.cfg.actor_entropy * entropy.mean(Kind::Float)
    }

    /// The next action the target critic scores in a TD target.
    pub fn target_action(&self, logits: &Tensor) -> Tensor {
        match self.cfg.target_action {
            TargetAction::Argmax => one_hot(&logits.argmax(-1, false)),
            TargetAction::Softmax => logits.softmax(-1, Kind::Float),
        }
    }

    pub fn actor_layers(&self, head: usize) -> Vec<ActorLayer> {
        self.actor
            .online
            .layers(head.min(self.actor.online.heads - 1))
    }

    /// Greedy actions of actor head `head`.
    pub fn act(&self, head: usize, obs: &[[f32; OBS_DIM]]) -> Vec<u8> {
        if obs.is_empty() {
            return Vec::new();
        }
        let heads = self.actor.online.heads;
        let head = head.min(heads - 1);
        let flat: Vec<f32> = obs.iter().flatten().copied().collect();
        let x = Tensor::from_slice(&flat)
            .view([1, obs.len() as i64, OBS_DIM as i64])
            .to_device(self.device);
        let x = if heads == 1 {
            x
        } else {
            x.expand([heads as i64, obs.len() as i64, OBS_DIM as i64], false)
        };
        let a = tch::no_grad(|| {
            self.actor
                .online
                .forward(&x)
                .get(head as i64)
                .argmax(-1, false)
        });
        Vec::<i64>::try_from(&a.to_device(Device::Cpu))
            .unwrap_or_default()
            .into_iter()
            .map(|v| v as u8)
            .collect()
    }

    /// Writes the checkpoint into `dir` atomically: everything goes into a sibling temporary
    /// directory first, which is then renamed to `dir` (the previous checkpoint, if any, is moved
    /// aside first and deleted last, so a crash leaves either the old or the new one whole).
    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        let parent = dir
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let base = dir
            .file_name()
            .with_context(|| format!("checkpoint path {} has no name", dir.display()))?;
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
        let sib = |tag: &str| -> PathBuf {
            parent.join(format!(
                ".{}.{tag}-{}",
                base.to_string_lossy(),
                std::process::id()
            ))
        };
        let tmp = sib("tmp");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .with_context(|| format!("removing stale {}", tmp.display()))?;
        }
        std::fs::create_dir(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        let mut tensors = Vec::new();
        tensors.extend(self.actor.online.named("actor"));
        tensors.extend(self.actor.target.named("actor_target"));
        tensors.extend(self.actor.adam.named("adam_actor"));
        tensors.extend(self.critic.online.named("critic"));
        tensors.extend(self.critic.target.named("critic_target"));
        tensors.extend(self.critic.adam.named("adam_critic"));
        if let Some(c2) = &self.critic2 {
            tensors.extend(c2.online.named("critic2"));
            tensors.extend(c2.target.named("critic2_target"));
            tensors.extend(c2.adam.named("adam_critic2"));
        }
        let tensors: Vec<(String, Tensor)> = tensors
            .into_iter()
            .map(|(n, t)| (n, t.to_device(Device::Cpu).contiguous()))
            .collect();
        Tensor::write_safetensors(&tensors, tmp.join("tensors.safetensors"))
            .with_context(|| format!("writing tensors into {}", tmp.display()))?;
        let meta = Meta {
            learner: self.info.name.into(),
            n_robots: self.n_robots,
            actor_sizes: self.actor.online.sizes.clone(),
            actor_heads: self.actor.online.heads,
            critic_sizes: self.critic.online.sizes.clone(),
            critic_heads: self.critic.online.heads,
            stats: self.stats,
            consecutive_bad: self.consecutive_bad,
            rng_state: self.rng.state,
            adam_actor_t: self.actor.adam.t,
            adam_critic_t: self.critic.adam.t,
            adam_critic2_t: self.critic2.as_ref().map(|c| c.adam.t),
            config: self.cfg.clone(),
        };
        std::fs::write(tmp.join("learner.json"), serde_json::to_vec_pretty(&meta)?)
            .with_context(|| format!("writing {}", tmp.join("learner.json").display()))?;
        if self.cfg.checkpoint_replay {
            std::fs::write(tmp.join("replay.bin"), self.replay.to_bytes())
                .with_context(|| format!("writing {}", tmp.join("replay.bin").display()))?;
        }
        let old = sib("old");
        if dir.exists() {
            if old.exists() {
                std::fs::remove_dir_all(&old)?;
            }
            std::fs::rename(dir, &old)
                .with_context(|| format!("moving aside {}", dir.display()))?;
        }
        std::fs::rename(&tmp, dir)
            .with_context(|| format!("renaming {} to {}", tmp.display(), dir.display()))?;
        if old.exists() {
            let _ = std::fs::remove_dir_all(&old);
        }
        Ok(())
    }

    /// Reads a checkpoint written by [`Core::save`]. Everything is checked before anything is
    /// replaced, so a failed load leaves the learner as it was.
    pub fn load(&mut self, dir: &Path) -> anyhow::Result<()> {
        let meta_path = dir.join("learner.json");
        let meta: Meta = serde_json::from_slice(
            &std::fs::read(&meta_path)
                .with_context(|| format!("reading {}", meta_path.display()))?,
        )
        .with_context(|| format!("parsing {}", meta_path.display()))?;
        if meta.learner != self.info.name || meta.n_robots != self.n_robots {
            bail!(
                "{}: checkpoint of learner {} for {} robots; this run is {} for {} robots",
                dir.display(),
                meta.learner,
                meta.n_robots,
                self.info.name,
                self.n_robots
            );
        }
        if meta.actor_sizes != self.actor.online.sizes
            || meta.critic_sizes != self.critic.online.sizes
        {
            bail!(
                "{}: checkpoint networks {:?} / {:?}; this run's learner.hidden gives {:?} / {:?}",
                dir.display(),
                meta.actor_sizes,
                meta.critic_sizes,
                self.actor.online.sizes,
                self.critic.online.sizes
            );
        }
        let tpath = dir.join("tensors.safetensors");
        let map: HashMap<String, Tensor> = Tensor::read_safetensors(&tpath)
            .with_context(|| format!("reading {}", tpath.display()))?
            .into_iter()
            .map(|(n, t)| (n, t.to_device(self.device)))
            .collect();
        let load = |net: &Net, p: &str, t: u64| -> anyhow::Result<Net> {
            let mut online = net.online.frozen_copy();
            online.load_named(&map, p)?;
            let online = online.trainable();
            let mut target = net.target.frozen_copy();
            target.load_named(&map, &format!("{p}_target"))?;
            let mut adam = Adam::new(
                &online.params(),
                self.cfg.lr,
                self.cfg.adam_betas,
                self.cfg.adam_eps,
                self.cfg.max_grad_norm,
            );
            adam.load_named(&map, &format!("adam_{p}"), t)?;
            Ok(Net {
                online,
                target,
                adam,
            })
        };
        let actor = load(&self.actor, "actor", meta.adam_actor_t)
            .with_context(|| format!("loading {}", tpath.display()))?;
        let critic = load(&self.critic, "critic", meta.adam_critic_t)
            .with_context(|| format!("loading {}", tpath.display()))?;
        let critic2 = match (&self.critic2, meta.adam_critic2_t) {
            (None, _) => None,
            (Some(c2), Some(t)) => Some(
                load(c2, "critic2", t).with_context(|| format!("loading {}", tpath.display()))?,
            ),
            (Some(_), None) => bail!(
                "{}: checkpoint has one critic; this run has learner.twin_critics = true \
                 (resume it with the run's setting, false)",
                dir.display()
            ),
        };
        let rpath = dir.join("replay.bin");
        let replay = if self.cfg.checkpoint_replay && rpath.exists() {
            let bytes =
                std::fs::read(&rpath).with_context(|| format!("reading {}", rpath.display()))?;
            let r = self
                .replay
                .from_bytes(&bytes)
                .map_err(|e| anyhow::anyhow!("{}: {e}", rpath.display()))?;
            Some(r)
        } else {
            None
        };
        if let Some(r) = replay {
            self.replay = r;
        }
        self.actor = actor;
        self.critic = critic;
        self.critic2 = critic2;
        self.rng.state = meta.rng_state;
        self.consecutive_bad = meta.consecutive_bad;
        self.stats = LearnerStats {
            replay_len: self.replay.len() as u64,
            ..meta.stats
        };
        Ok(())
    }
}

/// Joins the robots' transitions into joint steps for the multi-agent baselines, whether the
/// run loop passes a whole step at once (lockstep) or transitions as they arrive: a joint step is
/// complete when every robot id `0..n` has one transition. A second transition of a robot before
/// the step completed means a robot's transition was lost: the partial step is dropped (counted
/// in `skipped_incomplete`) and a new one begins.
#[derive(Debug)]
pub struct JointSteps {
    slots: Vec<Option<Transition>>,
}

impl JointSteps {
    pub fn new(n_robots: usize) -> Self {
        Self {
            slots: vec![None; n_robots],
        }
    }

    /// Feeds `step`; stores every joint step it completes into `core`'s memory (a joint step with
    /// a non-finite sample is dropped whole, each bad sample counted in `skipped_nonfinite`).
    pub fn observe(&mut self, core: &mut Core, step: &[Transition]) {
        for t in step {
            let r = t.robot as usize;
            if r >= self.slots.len() {
                core.stats.skipped_incomplete += 1;
                continue;
            }
            if self.slots[r].is_some() {
                core.stats.skipped_incomplete += 1;
                self.slots.iter_mut().for_each(|s| *s = None);
            }
            self.slots[r] = Some(t.clone());
            if self.slots.iter().all(Option::is_some) {
                let joint: Vec<Transition> =
                    self.slots.iter_mut().filter_map(Option::take).collect();
                let samples: Vec<Option<Sample>> =
                    joint.iter().map(|t| core.to_sample(t)).collect();
                if let Some(samples) = samples.into_iter().collect::<Option<Vec<_>>>() {
                    core.store(&samples);
                }
            }
        }
    }
}

/// one_hot(index) as float, `[..., N_ACTIONS]`.
pub fn one_hot(index: &Tensor) -> Tensor {
    index.one_hot(N_ACTIONS as i64).to_kind(Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn core(twin: bool) -> Core {
        let cfg = LearnerConfig {
            hidden: vec![8],
            twin_critics: twin,
            ..Default::default()
        };
        let spec = CoreSpec {
            info: &crate::learners::cma_sa_cc::INFO,
            actor_heads: 1,
            critic_heads: 1,
            critic_inputs: 6,
            replay_width: 1,
        };
        Core::new(&cfg, 1, 1, spec).unwrap()
    }

    #[test]
    fn target_value_is_the_smaller_of_the_twin_critics() {
        let x = Tensor::randn([1, 64, 6], (Kind::Float, Device::Cpu));
        let f = |m: &Mlp| m.forward(&x).squeeze_dim(-1);
        let one = core(false);
        assert!(one.critic2.is_none());
        assert!(one.target_value(f).equal(&f(&one.critic.target)));
        let two = core(true);
        let (a, b) = (
            f(&two.critic.target),
            f(&two.critic2.as_ref().unwrap().target),
        );
        assert!(two.target_value(f).equal(&a.minimum(&b)));
        // The twins start apart (else the minimum would be a no-op) ...
        assert!(a.ne_tensor(&b).any().int64_value(&[]) == 1);
        // ... and the first critic is drawn as without the switch.
        assert!(a.equal(&f(&one.critic.target)));
    }
}
