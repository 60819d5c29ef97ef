//! Adam and AdamW (PyTorch semantics), with per-parameter learning-rate scales and state
//! that can be saved and restored bit-exactly.

use crate::error::{Result, TensorError};
use crate::io::{FORMAT_KEY, load_tensors, match_tensors, save_tensors};
use crate::kernels;
use crate::param::{Gradients, ParamId, ParamStore};
use crate::tensor::Tensor;
use std::collections::BTreeMap;
use std::path::Path;

/// Hyper-parameters of [`Adam`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay β₁.
    pub beta1: f32,
    /// Second-moment decay β₂.
    pub beta2: f32,
    /// Denominator floor ε.
    pub eps: f32,
    /// Weight decay (L2 added to the gradient for Adam, decoupled for AdamW).
    pub weight_decay: f32,
    /// AdamW's decoupled weight decay `θ ← θ(1 − lr·λ)` instead of L2 in the gradient.
    pub decoupled: bool,
}

impl AdamConfig {
    /// Adam with β = (0.9, 0.999), ε = 1e-8, no weight decay.
    pub fn adam(lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            decoupled: false,
        }
    }

    /// AdamW with β = (0.9, 0.999), ε = 1e-8 and decoupled weight decay `weight_decay`.
    pub fn adamw(lr: f32, weight_decay: f32) -> Self {
        Self {
            weight_decay,
            decoupled: true,
            ..Self::adam(lr)
        }
    }

    fn validate(&self) -> Result<()> {
        let ok = self.lr >= 0.0
            && (0.0..1.0).contains(&self.beta1)
            && (0.0..1.0).contains(&self.beta2)
            && self.eps > 0.0
            && self.weight_decay >= 0.0;
        if !ok {
            return Err(TensorError::Invalid {
                op: "Adam",
                reason: format!("invalid configuration {self:?}"),
            });
        }
        Ok(())
    }
}

/// One parameter's Adam update (PyTorch's formula): `g ← g + l2·θ`, `m ← β₁m + (1 − β₁)g`,
/// `v ← β₂v + (1 − β₂)g²`, `θ ← θ·decay − step_size·m / (√v·inv_bc2 + ε)`.
struct AdamUpdate<'a> {
    p: &'a mut [f32],
    m: &'a mut [f32],
    v: &'a mut [f32],
    g: &'a [f32],
    step_size: f32,
    inv_bc2: f32,
    decay: f32,
    l2: f32,
    cfg: AdamConfig,
}

impl kernels::Kernel for AdamUpdate<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let n = self.p.len();
        let (m, v, g) = (&mut self.m[..n], &mut self.v[..n], &self.g[..n]);
        let (b1, b2, eps) = (self.cfg.beta1, self.cfg.beta2, self.cfg.eps);
        let (step_size, inv_bc2, decay, l2) = (self.step_size, self.inv_bc2, self.decay, self.l2);
        for (((p, m), v), &g) in self.p.iter_mut().zip(m).zip(v).zip(g) {
            let gi = g + l2 * *p;
            *m = b1 * *m + (1.0 - b1) * gi;
            *v = b2 * *v + (1.0 - b2) * gi * gi;
            let denom = v.sqrt() * inv_bc2 + eps;
            *p = *p * decay - step_size * *m / denom;
        }
    }
}

/// Adam / AdamW over a list of parameters of one store.
#[derive(Clone, Debug)]
pub struct Adam {
    cfg: AdamConfig,
    params: Vec<ParamId>,
    lr_scale: Vec<f32>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
}

impl Adam {
    /// An optimizer over `params` (distinct ids of `store`) with zero moments.
    pub fn new(cfg: AdamConfig, store: &ParamStore, params: Vec<ParamId>) -> Result<Self> {
        cfg.validate()?;
        let mut seen = vec![false; store.len()];
        for &id in &params {
            if id.index() >= store.len() {
                return Err(TensorError::Invalid {
                    op: "Adam::new",
                    reason: format!(
                        "parameter id {} outside a store of {}",
                        id.index(),
                        store.len()
                    ),
                });
            }
            if std::mem::replace(&mut seen[id.index()], true) {
                return Err(TensorError::Param {
                    name: store.name(id).to_string(),
                    reason: "listed twice in one optimizer".into(),
                });
            }
        }
        let zeros = |id: &ParamId| Tensor::zeros(store.get(*id).rows(), store.get(*id).cols());
        Ok(Self {
            cfg,
            m: params.iter().map(zeros).collect(),
            v: params.iter().map(zeros).collect(),
            lr_scale: vec![1.0; params.len()],
            params,
            step: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AdamConfig {
        &self.cfg
    }

    /// Sets the base learning rate.
    pub fn set_lr(&mut self, lr: f32) {
        self.cfg.lr = lr;
    }

    /// Multiplies the learning rate of `ids` by `scale` (TD-MPC2's encoder scale 0.3).
    pub fn set_lr_scale(&mut self, ids: &[ParamId], scale: f32) -> Result<()> {
        for id in ids {
            let k =
                self.params
                    .iter()
                    .position(|p| p == id)
                    .ok_or_else(|| TensorError::Invalid {
                        op: "Adam::set_lr_scale",
                        reason: format!("parameter id {} is not in this optimizer", id.index()),
                    })?;
            self.lr_scale[k] = scale;
        }
        Ok(())
    }

    /// The parameters this optimizer updates.
    pub fn params(&self) -> &[ParamId] {
        &self.params
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update of every parameter from `grads` (clip first if wanted).
    pub fn step(&mut self, store: &mut ParamStore, grads: &Gradients) -> Result<()> {
        if grads.len() != store.len() {
            return Err(TensorError::Invalid {
                op: "Adam::step",
                reason: format!(
                    "gradients cover {} parameters, the store has {}",
                    grads.len(),
                    store.len()
                ),
            });
        }
        self.step += 1;
        let t = self.step as i32;
        let c = self.cfg;
        let bc1 = 1.0 - (c.beta1 as f64).powi(t);
        let bc2_sqrt = (1.0 - (c.beta2 as f64).powi(t)).sqrt();
        let inv_bc2 = (1.0 / bc2_sqrt) as f32;
        // Each parameter's entries are updated in vectors of the CPU's widest instruction set:
        // the same operations in the same order as one entry at a time (no fused
        // multiply-adds, exact `sqrt` and division), so the result does not depend on it.
        for (k, &id) in self.params.iter().enumerate() {
            let lr = c.lr * self.lr_scale[k];
            kernels::simd(AdamUpdate {
                p: store.get_mut(id).data_mut(),
                m: self.m[k].data_mut(),
                v: self.v[k].data_mut(),
                g: grads.get(id).data(),
                step_size: (lr as f64 / bc1) as f32,
                inv_bc2,
                decay: if c.decoupled {
                    1.0 - lr * c.weight_decay
                } else {
                    1.0
                },
                l2: if c.decoupled { 0.0 } else { c.weight_decay },
                cfg: c,
            });
        }
        Ok(())
    }

    /// Saves the moments (`m.<param path>`, `v.<param path>`), the learning-rate scales and
    /// the step count, so that training resumes bit-identically.
    pub fn save(&self, path: &Path, store: &ParamStore) -> Result<()> {
        let mut meta = BTreeMap::new();
        meta.insert(FORMAT_KEY.to_string(), "graphop.adam.v1".to_string());
        meta.insert("step".to_string(), self.step.to_string());
        meta.insert("config".to_string(), format!("{:?}", self.cfg));
        let names: Vec<(String, String)> = self
            .params
            .iter()
            .map(|&id| {
                (
                    format!("m.{}", store.name(id)),
                    format!("v.{}", store.name(id)),
                )
            })
            .collect();
        let scales = Tensor::from_vec(1, self.lr_scale.len(), self.lr_scale.clone())?;
        let mut tensors: Vec<(&str, &Tensor)> = Vec::with_capacity(2 * names.len() + 1);
        for (k, (mn, vn)) in names.iter().enumerate() {
            tensors.push((mn, &self.m[k]));
            tensors.push((vn, &self.v[k]));
        }
        tensors.push(("lr_scale", &scales));
        save_tensors(path, &tensors, &meta)
    }

    /// Restores state saved by [`Adam::save`] for the same parameter list (checked by name
    /// and shape; nothing changes on error). The configuration stays as constructed.
    pub fn load(&mut self, path: &Path, store: &ParamStore) -> Result<()> {
        let (loaded, meta) = load_tensors(path)?;
        let bad = |reason: String| TensorError::Checkpoint {
            path: path.to_path_buf(),
            reason,
        };
        if meta.get(FORMAT_KEY).map(String::as_str) != Some("graphop.adam.v1") {
            return Err(bad(format!(
                "metadata `{FORMAT_KEY}` is not graphop.adam.v1"
            )));
        }
        let step: u64 = meta
            .get("step")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("metadata `step` is missing or not an integer".into()))?;
        let mut expected = Vec::with_capacity(2 * self.params.len() + 1);
        for &id in &self.params {
            let shape = store.get(id).shape();
            expected.push((format!("m.{}", store.name(id)), shape));
            expected.push((format!("v.{}", store.name(id)), shape));
        }
        expected.push(("lr_scale".to_string(), (1, self.params.len())));
        let mut values = match_tensors(path, loaded, &expected)?;
        let scales = values.pop().expect("lr_scale is expected");
        for k in 0..self.params.len() {
            self.m[k] = std::mem::replace(&mut values[2 * k], Tensor::zeros(0, 0));
            self.v[k] = std::mem::replace(&mut values[2 * k + 1], Tensor::zeros(0, 0));
        }
        self.lr_scale = scales.into_vec();
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vector_step_equals_the_entrywise_formula_bit_for_bit() {
        // Lengths that leave vector tails; Adam and AdamW, with a learning-rate scale.
        for cfg in [AdamConfig::adam(3e-4), AdamConfig::adamw(1e-2, 0.1)] {
            let mut s = ParamStore::new();
            let ids: Vec<ParamId> = [(37, 5), (1, 3), (64, 64), (1, 1)]
                .iter()
                .enumerate()
                .map(|(k, &(r, c))| {
                    let t = Tensor::from_vec(
                        r,
                        c,
                        (0..r * c)
                            .map(|i| ((i * 13 + k) as f32 * 0.11).sin())
                            .collect(),
                    )
                    .unwrap();
                    s.add(format!("p{k}"), t).unwrap()
                })
                .collect();
            let mut g = Gradients::new(&s);
            let mut opt = Adam::new(cfg, &s, ids.clone()).unwrap();
            opt.set_lr_scale(&ids[1..2], 0.3).unwrap();
            let mut want: Vec<Vec<f32>> = ids.iter().map(|&id| s.get(id).data().to_vec()).collect();
            let mut mv: Vec<(Vec<f32>, Vec<f32>)> = want
                .iter()
                .map(|p| (vec![0.0; p.len()], vec![0.0; p.len()]))
                .collect();
            for step in 1..=3i32 {
                for (k, &id) in ids.iter().enumerate() {
                    for (i, v) in g.get_mut(id).data_mut().iter_mut().enumerate() {
                        *v = ((i * 7 + k) as f32 * 0.37 + step as f32).cos() * 0.01;
                    }
                }
                opt.step(&mut s, &g).unwrap();
                let bc1 = 1.0 - (cfg.beta1 as f64).powi(step);
                let inv_bc2 = (1.0 / (1.0 - (cfg.beta2 as f64).powi(step)).sqrt()) as f32;
                for (k, &id) in ids.iter().enumerate() {
                    let lr = cfg.lr * if k == 1 { 0.3 } else { 1.0 };
                    let step_size = (lr as f64 / bc1) as f32;
                    let (decay, l2) = if cfg.decoupled {
                        (1.0 - lr * cfg.weight_decay, 0.0)
                    } else {
                        (1.0, cfg.weight_decay)
                    };
                    let (m, v) = &mut mv[k];
                    let p = &mut want[k];
                    let gr = g.get(id).data();
                    for i in 0..p.len() {
                        let gi = gr[i] + l2 * p[i];
                        m[i] = cfg.beta1 * m[i] + (1.0 - cfg.beta1) * gi;
                        v[i] = cfg.beta2 * v[i] + (1.0 - cfg.beta2) * gi * gi;
                        let denom = v[i].sqrt() * inv_bc2 + cfg.eps;
                        p[i] = p[i] * decay - step_size * m[i] / denom;
                    }
                    assert_eq!(s.get(id).data(), &p[..], "{cfg:?}, step {step}, p{k}");
                }
            }
        }
    }

    #[test]
    fn first_step_moves_by_lr_in_the_gradient_sign() {
        let mut s = ParamStore::new();
        let a = s
            .add("a", Tensor::from_vec(1, 3, vec![1.0, 1.0, 1.0]).unwrap())
            .unwrap();
        let mut g = Gradients::new(&s);
        g.get_mut(a).data_mut().copy_from_slice(&[0.5, -2.0, 0.0]);
        let mut opt = Adam::new(AdamConfig::adam(0.1), &s, vec![a]).unwrap();
        opt.step(&mut s, &g).unwrap();
        let p = s.get(a).data();
        // Bias-corrected first step: Δ = −lr·g/(|g| + ε).
        assert!(
            (p[0] - 0.9).abs() < 1e-6 && (p[1] - 1.1).abs() < 1e-6 && p[2] == 1.0,
            "{p:?}"
        );
    }

    #[test]
    fn adamw_decays_decoupled_and_adam_minimizes_a_quadratic() {
        let mut s = ParamStore::new();
        let a = s.add("a", Tensor::full(1, 1, 2.0)).unwrap();
        let g = Gradients::new(&s);
        let mut opt = Adam::new(AdamConfig::adamw(0.1, 0.5), &s, vec![a]).unwrap();
        opt.step(&mut s, &g).unwrap();
        assert!((s.get(a).data()[0] - 2.0 * (1.0 - 0.05)).abs() < 1e-6);
        // Adam on (x − 3)²: converges.
        let mut s = ParamStore::new();
        let x = s.add("x", Tensor::zeros(1, 1)).unwrap();
        let mut g = Gradients::new(&s);
        let mut opt = Adam::new(AdamConfig::adam(0.05), &s, vec![x]).unwrap();
        for _ in 0..2000 {
            let v = s.get(x).data()[0];
            g.get_mut(x).data_mut()[0] = 2.0 * (v - 3.0);
            opt.step(&mut s, &g).unwrap();
        }
        assert!((s.get(x).data()[0] - 3.0).abs() < 1e-2);
        assert!(Adam::new(AdamConfig::adam(0.1), &s, vec![x, x]).is_err());
    }

    #[test]
    fn save_and_load_resume_bit_identically() {
        let dir = std::env::temp_dir().join(format!("graphop-tensor-adam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = ParamStore::new();
        let a = s
            .add(
                "net.w",
                Tensor::from_vec(2, 2, vec![0.3, -0.2, 0.1, 0.7]).unwrap(),
            )
            .unwrap();
        let b = s.add("net.b", Tensor::zeros(1, 2)).unwrap();
        let mut g = Gradients::new(&s);
        let grad_at = |k: usize, g: &mut Gradients| {
            for (i, v) in g.get_mut(a).data_mut().iter_mut().enumerate() {
                *v = ((k * 7 + i) as f32 * 0.37).sin();
            }
            g.get_mut(b)
                .data_mut()
                .copy_from_slice(&[0.1 * k as f32, -0.05]);
        };
        let mut opt = Adam::new(AdamConfig::adamw(1e-2, 0.01), &s, vec![a, b]).unwrap();
        opt.set_lr_scale(&[b], 0.3).unwrap();
        for k in 0..3 {
            grad_at(k, &mut g);
            opt.step(&mut s, &g).unwrap();
        }
        s.save(&dir.join("p.safetensors"), &BTreeMap::new())
            .unwrap();
        opt.save(&dir.join("o.safetensors"), &s).unwrap();
        let mut s2 = s.clone();
        let mut opt2 = Adam::new(AdamConfig::adamw(1e-2, 0.01), &s2, vec![a, b]).unwrap();
        s2.load(&dir.join("p.safetensors")).unwrap();
        opt2.load(&dir.join("o.safetensors"), &s2).unwrap();
        assert_eq!(opt2.steps(), 3);
        for k in 3..6 {
            grad_at(k, &mut g);
            opt.step(&mut s, &g).unwrap();
            opt2.step(&mut s2, &g).unwrap();
        }
        for id in [a, b] {
            let same = s
                .get(id)
                .data()
                .iter()
                .zip(s2.get(id).data())
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "{} diverged after resume", s.name(id));
        }
        // Loading into an optimizer over other parameters fails by name.
        let mut opt3 = Adam::new(AdamConfig::adam(1e-2), &s2, vec![a]).unwrap();
        let err = opt3
            .load(&dir.join("o.safetensors"), &s2)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("lr_scale") || err.contains("unexpected tensors"),
            "{err}"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}
