//! Actor and critic MLPs on tch (paper Sec. V: two hidden layers of 512, ReLU).
//!
//! One [`Mlp`] can hold `heads` independent networks of the same shape stacked along a leading
//! dimension (weights `[heads, out, in]`), evaluated together with one batched matmul. The shared
//! policy of CMA-SA&CC and MADPG-TDEC is `heads = 1`; STAPP's per-agent actors and critics are
//! `heads = n_robots`, so its per-agent networks cost one kernel launch per layer, not n.
//!
//! Parameters are plain tensors (not `nn::VarStore`) so the learner controls their initialisation
//! (its own seeded RNG, reproducible under parallel tests), the soft target update, the optimiser
//! ([`crate::adam`]) and the checkpoint names.

use crate::learner::ActorLayer;
use crate::rng::Rng;
use anyhow::{bail, Context};
use std::collections::HashMap;
use tch::{Device, Kind, Tensor};

/// A ReLU multilayer perceptron (no activation after the last layer), possibly `heads` of them.
#[derive(Debug)]
pub struct Mlp {
    pub heads: usize,
    /// Layer widths, input first: e.g. `[29, 512, 512, 5]`.
    pub sizes: Vec<usize>,
    /// `ws[l]`: `[heads, sizes[l+1], sizes[l]]`.
    ws: Vec<Tensor>,
    /// `bs[l]`: `[heads, sizes[l+1]]`.
    bs: Vec<Tensor>,
}

impl Mlp {
    /// PyTorch's `nn.Linear` initialisation (what the authors' code used): weights and biases
    /// uniform in `[-1/sqrt(in), 1/sqrt(in)]`, drawn from `rng` so a seed fixes them.
    pub fn new(heads: usize, sizes: &[usize], rng: &mut Rng, device: Device) -> Self {
        let mut ws = Vec::new();
        let mut bs = Vec::new();
        for l in 0..sizes.len() - 1 {
            let (i, o) = (sizes[l], sizes[l + 1]);
            let bound = 1.0 / (i as f32).sqrt();
            let w: Vec<f32> = (0..heads * o * i).map(|_| rng.uniform_sym(bound)).collect();
            let b: Vec<f32> = (0..heads * o).map(|_| rng.uniform_sym(bound)).collect();
            let w = Tensor::from_slice(&w)
                .view([heads as i64, o as i64, i as i64])
                .to_device(device);
            let b = Tensor::from_slice(&b)
                .view([heads as i64, o as i64])
                .to_device(device);
            ws.push(w.set_requires_grad(true));
            bs.push(b.set_requires_grad(true));
        }
        Self {
            heads,
            sizes: sizes.to_vec(),
            ws,
            bs,
        }
    }

    /// A copy with the same values that tracks no gradient (a target network, Algorithm 2 line 2:
    /// "initialize the actor and critic networks with the same weights").
    pub fn frozen_copy(&self) -> Self {
        let c = |t: &Tensor| t.detach().copy().set_requires_grad(false);
        Self {
            heads: self.heads,
            sizes: self.sizes.clone(),
            ws: self.ws.iter().map(c).collect(),
            bs: self.bs.iter().map(c).collect(),
        }
    }

    /// A view of the same weights as constants: gradients flow to the input, not to the weights.
    /// The actor loss uses the critic this way, so its backward pass skips the critic's weight
    /// gradients (which the actor step would discard anyway).
    pub fn detached(&self) -> Self {
        let d = |v: &Vec<Tensor>| v.iter().map(|t| t.detach()).collect();
        Self {
            heads: self.heads,
            sizes: self.sizes.clone(),
            ws: d(&self.ws),
            bs: d(&self.bs),
        }
    }

    /// Makes a (frozen) copy trainable again: its tensors become gradient-tracking leaves.
    pub fn trainable(self) -> Self {
        let t = |v: Vec<Tensor>| v.into_iter().map(|t| t.set_requires_grad(true)).collect();
        Self {
            heads: self.heads,
            sizes: self.sizes,
            ws: t(self.ws),
            bs: t(self.bs),
        }
    }

    /// `x`: `[heads, batch, in]` -> `[heads, batch, out]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let last = self.ws.len() - 1;
        let mut h = x.shallow_clone();
        for (l, (w, b)) in self.ws.iter().zip(&self.bs).enumerate() {
            h = if self.heads == 1 {
                h.linear(&w.get(0), Some(b.get(0)))
            } else {
                h.matmul(&w.transpose(1, 2)) + b.unsqueeze(1)
            };
            if l < last {
                h = h.relu();
            }
        }
        h
    }

    /// The trainable tensors, in a fixed order (w0, b0, w1, b1, ...). Shallow clones: they share
    /// storage and gradients with the network.
    pub fn params(&self) -> Vec<Tensor> {
        self.ws
            .iter()
            .zip(&self.bs)
            .flat_map(|(w, b)| [w.shallow_clone(), b.shallow_clone()])
            .collect()
    }

    /// theta' <- tau theta + (1 - tau) theta' (Algorithm 2, lines 11 and 13).
    pub fn soft_update_from(&mut self, online: &Mlp, tau: f64) {
        tch::no_grad(|| {
            for (t, o) in self.params().iter_mut().zip(online.params()) {
                let new = &o * tau + &*t * (1.0 - tau);
                t.copy_(&new);
            }
        });
    }

    /// Named tensors for a checkpoint: `{prefix}.w{l}`, `{prefix}.b{l}`.
    pub fn named(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut v = Vec::new();
        for (l, (w, b)) in self.ws.iter().zip(&self.bs).enumerate() {
            v.push((format!("{prefix}.w{l}"), w.detach()));
            v.push((format!("{prefix}.b{l}"), b.detach()));
        }
        v
    }

    /// Copies the values saved by [`Mlp::named`] into this network; shapes must match.
    pub fn load_named(
        &mut self,
        map: &HashMap<String, Tensor>,
        prefix: &str,
    ) -> anyhow::Result<()> {
        let names: Vec<String> = (0..self.ws.len())
            .flat_map(|l| [format!("{prefix}.w{l}"), format!("{prefix}.b{l}")])
            .collect();
        // Check everything first so a bad checkpoint changes nothing.
        for (name, p) in names.iter().zip(self.params()) {
            let t = map
                .get(name)
                .with_context(|| format!("checkpoint lacks tensor {name}"))?;
            if t.size() != p.size() {
                bail!(
                    "checkpoint tensor {name} has shape {:?}; this network needs {:?}",
                    t.size(),
                    p.size()
                );
            }
        }
        tch::no_grad(|| {
            for (name, mut p) in names.iter().zip(self.params()) {
                p.copy_(&map[name]);
            }
        });
        Ok(())
    }

    /// The float layers of head `head`, weights row-major `[out][in]`.
    pub fn layers(&self, head: usize) -> Vec<ActorLayer> {
        self.ws
            .iter()
            .zip(&self.bs)
            .map(|(w, b)| {
                let w = w
                    .get(head as i64)
                    .detach()
                    .to_device(Device::Cpu)
                    .to_kind(Kind::Float)
                    .contiguous();
                let b = b
                    .get(head as i64)
                    .detach()
                    .to_device(Device::Cpu)
                    .to_kind(Kind::Float)
                    .contiguous();
                let (o, i) = (w.size()[0] as usize, w.size()[1] as usize);
                ActorLayer {
                    inputs: i,
                    outputs: o,
                    weights: to_vec(&w.flatten(0, -1)),
                    bias: to_vec(&b),
                }
            })
            .collect()
    }
}

/// A 1-D float tensor's values (empty on a conversion failure, which cannot happen for the
/// contiguous CPU float tensors this module builds).
pub fn to_vec(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(m: &Mlp) -> Vec<f32> {
        m.params()
            .iter()
            .flat_map(|p| to_vec(&p.detach().flatten(0, -1)))
            .collect()
    }

    /// Algorithm 2, lines 11 and 13: theta' <- tau theta + (1 - tau) theta'.
    #[test]
    fn soft_update_is_the_convex_combination() {
        let mut rng = Rng::new(1);
        let online = Mlp::new(2, &[3, 4, 2], &mut rng, Device::Cpu);
        let mut target = Mlp::new(2, &[3, 4, 2], &mut rng, Device::Cpu).frozen_copy();
        let (o, t0) = (flat(&online), flat(&target));
        target.soft_update_from(&online, 0.1);
        let t1 = flat(&target);
        for ((o, a), b) in o.iter().zip(&t0).zip(&t1) {
            assert!((0.1 * o + 0.9 * a - b).abs() < 1e-6);
        }
        target.soft_update_from(&online, 1.0);
        assert_eq!(flat(&target), flat(&online));
    }

    /// Heads are independent networks: head 1's output does not depend on head 0's input.
    #[test]
    fn heads_are_independent_and_layers_match_forward() {
        let mut rng = Rng::new(2);
        let net = Mlp::new(2, &[3, 8, 2], &mut rng, Device::Cpu);
        let x = Tensor::from_slice(&[0.1f32, 0.2, 0.3, 0.4, 0.5, 0.6]).view([2, 1, 3]);
        let y = net.forward(&x);
        let x2 = Tensor::from_slice(&[9.0f32, 9.0, 9.0, 0.4, 0.5, 0.6]).view([2, 1, 3]);
        let y2 = net.forward(&x2);
        assert_eq!(
            to_vec(&y.get(1).flatten(0, -1)),
            to_vec(&y2.get(1).flatten(0, -1))
        );
        assert_ne!(
            to_vec(&y.get(0).flatten(0, -1)),
            to_vec(&y2.get(0).flatten(0, -1))
        );
        let l = net.layers(1);
        assert_eq!(
            (l[0].inputs, l[0].outputs, l[1].inputs, l[1].outputs),
            (3, 8, 8, 2)
        );
    }
}
