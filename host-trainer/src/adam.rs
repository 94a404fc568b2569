//! Adam (Kingma & Ba 2015) over plain tensors, with its state exposed for checkpoints.
//!
//! tch 0.26's `nn::Optimizer` wraps libtorch's C++ optimiser and offers no way to read or write its
//! moment estimates, so a resumed run would restart Adam from zero (a visible jump in the losses).
//! This is the same update as `torch.optim.Adam` (no weight decay, no amsgrad), with `m`, `v` and
//! the step count saved next to the weights.

use anyhow::{bail, Context};
use std::collections::HashMap;
use tch::Tensor;

#[derive(Debug)]
pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Clip the global gradient norm to this before the step (0 = off).
    pub max_grad_norm: f64,
    /// Steps taken (bias correction uses it).
    pub t: u64,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    /// One work buffer per parameter (not saved).
    scratch: Vec<Tensor>,
}

/// Why a step was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepError {
    /// A gradient held NaN or an infinity; nothing was changed.
    NonFiniteGradient,
}

impl Adam {
    pub fn new(
        params: &[Tensor],
        lr: f64,
        betas: (f64, f64),
        eps: f64,
        max_grad_norm: f64,
    ) -> Self {
        let z = |p: &Tensor| p.detach().zeros_like();
        Self {
            lr,
            beta1: betas.0,
            beta2: betas.1,
            eps,
            max_grad_norm,
            t: 0,
            m: params.iter().map(z).collect(),
            v: params.iter().map(z).collect(),
            scratch: params.iter().map(z).collect(),
        }
    }

    /// Zeroes the gradients of `params` (call before `backward`).
    pub fn zero_grad(params: &mut [Tensor]) {
        for p in params {
            p.zero_grad();
        }
    }

    /// One Adam step from the gradients `backward` left on `params`. Refuses (and changes nothing)
    /// when a gradient is not finite. Every operation is in place on preallocated buffers: with
    /// fresh temporaries per operation the step cost as much as the critic's forward and backward
    /// pass (allocation of 1 MB tensors dominated).
    pub fn step(&mut self, params: &mut [Tensor]) -> Result<(), StepError> {
        tch::no_grad(|| {
            let grads: Vec<Option<Tensor>> = params
                .iter()
                .map(|p| {
                    let g = p.grad();
                    g.defined().then_some(g)
                })
                .collect();
            let sq: f64 = grads
                .iter()
                .flatten()
                .map(|g| g.norm().double_value(&[]).powi(2))
                .sum();
            if !sq.is_finite() {
                return Err(StepError::NonFiniteGradient);
            }
            let norm = sq.sqrt();
            let clip = if self.max_grad_norm > 0.0 && norm > self.max_grad_norm {
                self.max_grad_norm / (norm + 1e-6)
            } else {
                1.0
            };
            if self.scratch.len() != self.m.len() {
                self.scratch = self.m.iter().map(|m| m.zeros_like()).collect();
            }
            self.t += 1;
            let bc1 = 1.0 - self.beta1.powi(self.t as i32);
            let bc2 = 1.0 - self.beta2.powi(self.t as i32);
            let step = self.lr / bc1;
            for (((p, g), (m, v)), s) in params
                .iter_mut()
                .zip(grads)
                .zip(self.m.iter_mut().zip(self.v.iter_mut()))
                .zip(self.scratch.iter_mut())
            {
                let Some(g) = g else { continue };
                // m <- b1 m + (1 - b1) c g   (c: the clip factor)
                s.copy_(&g);
                if clip < 1.0 {
                    let _ = s.g_mul_scalar_(clip);
                }
                let _ = m.lerp_(s, 1.0 - self.beta1);
                // v <- b2 v + (1 - b2) (c g)^2
                let _ = s.g_mul_scalar_((1.0 - self.beta2).sqrt());
                let _ = v.g_mul_scalar_(self.beta2).addcmul_(s, s);
                // p <- p - lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps)
                s.copy_(v);
                let _ = s
                    .sqrt_()
                    .g_mul_scalar_(1.0 / bc2.sqrt())
                    .g_add_scalar_(self.eps)
                    .g_mul_scalar_(-1.0 / step);
                let _ = p.addcdiv_(m, s);
            }
            Ok(())
        })
    }

    /// Moment tensors for a checkpoint: `{prefix}.m{i}`, `{prefix}.v{i}`.
    pub fn named(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (i, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            out.push((format!("{prefix}.m{i}"), m.shallow_clone()));
            out.push((format!("{prefix}.v{i}"), v.shallow_clone()));
        }
        out
    }

    /// Restores what [`Adam::named`] wrote plus the step count; shapes must match.
    pub fn load_named(
        &mut self,
        map: &HashMap<String, Tensor>,
        prefix: &str,
        t: u64,
    ) -> anyhow::Result<()> {
        let mut new_m = Vec::new();
        let mut new_v = Vec::new();
        for (i, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            for (kind, cur, out) in [("m", m, &mut new_m), ("v", v, &mut new_v)] {
                let name = format!("{prefix}.{kind}{i}");
                let t = map
                    .get(&name)
                    .with_context(|| format!("checkpoint lacks tensor {name}"))?;
                if t.size() != cur.size() {
                    bail!(
                        "checkpoint tensor {name} has shape {:?}; expected {:?}",
                        t.size(),
                        cur.size()
                    );
                }
                out.push(t.to_device(cur.device()).copy());
            }
        }
        self.m = new_m;
        self.v = new_v;
        self.t = t;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam must minimise a simple quadratic, and match torch.optim.Adam's first step: with
    /// bias correction the first step moves every coordinate by lr * sign(g).
    #[test]
    fn first_step_is_lr_sign_and_quadratic_falls() {
        let x = Tensor::from_slice(&[3.0f32, -2.0]).set_requires_grad(true);
        let mut ps = vec![x.shallow_clone()];
        let mut adam = Adam::new(&ps, 0.1, (0.9, 0.999), 1e-8, 0.0);
        let loss = x.square().sum(tch::Kind::Float);
        Adam::zero_grad(&mut ps);
        loss.backward();
        adam.step(&mut ps).unwrap();
        let v = Vec::<f32>::try_from(&x.detach()).unwrap();
        assert!(
            (v[0] - 2.9).abs() < 1e-5 && (v[1] + 1.9).abs() < 1e-5,
            "{v:?}"
        );
        for _ in 0..300 {
            Adam::zero_grad(&mut ps);
            x.square().sum(tch::Kind::Float).backward();
            adam.step(&mut ps).unwrap();
        }
        let end = x.square().sum(tch::Kind::Float).double_value(&[]);
        assert!(end < 0.05, "quadratic did not fall: {end}");
    }

    #[test]
    fn nonfinite_gradient_is_refused_without_change() {
        let x = Tensor::from_slice(&[1.0f32]).set_requires_grad(true);
        let mut ps = vec![x.shallow_clone()];
        let mut adam = Adam::new(&ps, 0.1, (0.9, 0.999), 1e-8, 0.0);
        (&x * f64::NAN).sum(tch::Kind::Float).backward();
        assert_eq!(adam.step(&mut ps), Err(StepError::NonFiniteGradient));
        assert_eq!(adam.t, 0);
        assert_eq!(Vec::<f32>::try_from(&x.detach()).unwrap(), vec![1.0]);
    }
}
