//! Named parameters, their gradients, and the module convention.
//!
//! Every trainable tensor lives in one [`ParamStore`] under a dotted path such as
//! `basis.layer0.weight`. Modules keep only [`ParamId`]s and list them through [`Module`], so
//! optimizers, checkpoints and Polyak updates work on any model alike.

use crate::error::{Result, Shape, TensorError};
use crate::tensor::Tensor;
use rayon::prelude::*;
use std::collections::HashMap;

/// Handle of one parameter in a [`ParamStore`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParamId(pub(crate) usize);

impl ParamId {
    /// Position of the parameter in its store (registration order).
    pub fn index(self) -> usize {
        self.0
    }
}

/// All parameters of a model, by name, in registration order.
#[derive(Clone, Debug, Default)]
pub struct ParamStore {
    names: Vec<String>,
    values: Vec<Tensor>,
    by_name: HashMap<String, ParamId>,
}

impl ParamStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers `value` under `name`; names must be unique.
    pub fn add(&mut self, name: impl Into<String>, value: Tensor) -> Result<ParamId> {
        let name = name.into();
        if name.is_empty() {
            return Err(TensorError::Param {
                name,
                reason: "empty parameter name".into(),
            });
        }
        if self.by_name.contains_key(&name) {
            return Err(TensorError::Param {
                name,
                reason: "registered twice".into(),
            });
        }
        let id = ParamId(self.values.len());
        self.by_name.insert(name.clone(), id);
        self.names.push(name);
        self.values.push(value);
        Ok(id)
    }

    /// Number of parameters (tensors, not scalars).
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether no parameter is registered.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Total number of scalar entries.
    pub fn num_scalars(&self) -> usize {
        self.values.iter().map(Tensor::len).sum()
    }

    /// The value of `id`.
    pub fn get(&self, id: ParamId) -> &Tensor {
        &self.values[id.0]
    }

    /// The value of `id`, mutable.
    pub fn get_mut(&mut self, id: ParamId) -> &mut Tensor {
        &mut self.values[id.0]
    }

    /// The full path of `id`.
    pub fn name(&self, id: ParamId) -> &str {
        &self.names[id.0]
    }

    /// The id registered under `name`.
    pub fn id(&self, name: &str) -> Option<ParamId> {
        self.by_name.get(name).copied()
    }

    /// All ids in registration order.
    pub fn ids(&self) -> Vec<ParamId> {
        (0..self.values.len()).map(ParamId).collect()
    }

    /// Ids whose path starts with `prefix` followed by `.` (or equals it), in registration
    /// order: `ids_with_prefix("value")` selects `value.layer0.weight` but not
    /// `value_target.layer0.weight`.
    pub fn ids_with_prefix(&self, prefix: &str) -> Vec<ParamId> {
        self.names
            .iter()
            .enumerate()
            .filter(|(_, n)| {
                n.as_str() == prefix
                    || (n.starts_with(prefix) && n.as_bytes().get(prefix.len()) == Some(&b'.'))
            })
            .map(|(i, _)| ParamId(i))
            .collect()
    }

    /// `(name, value)` pairs in registration order.
    pub fn iter(&self) -> impl Iterator<Item = (ParamId, &str, &Tensor)> {
        self.names
            .iter()
            .zip(&self.values)
            .enumerate()
            .map(|(i, (n, v))| (ParamId(i), n.as_str(), v))
    }

    /// Polyak (soft) update `target ← (1 − τ)·target + τ·source`, pairwise over two id lists
    /// of equal length and matching shapes (TD-MPC2 uses τ = 0.01 for its target Q).
    pub fn polyak_update(
        &mut self,
        target: &[ParamId],
        source: &[ParamId],
        tau: f32,
    ) -> Result<()> {
        if target.len() != source.len() {
            return Err(TensorError::Invalid {
                op: "polyak_update",
                reason: format!(
                    "{} target parameters but {} source parameters",
                    target.len(),
                    source.len()
                ),
            });
        }
        if !(0.0..=1.0).contains(&tau) {
            return Err(TensorError::Invalid {
                op: "polyak_update",
                reason: format!("tau {tau} outside [0, 1]"),
            });
        }
        for (&t, &s) in target.iter().zip(source) {
            self.check_same_shape("polyak_update", t, s)?;
        }
        for (&t, &s) in target.iter().zip(source) {
            if t == s {
                continue;
            }
            let (dst, src) = if t.0 < s.0 {
                let (lo, hi) = self.values.split_at_mut(s.0);
                (&mut lo[t.0], &hi[0])
            } else {
                let (lo, hi) = self.values.split_at_mut(t.0);
                (&mut hi[0], &lo[s.0])
            };
            for (d, &v) in dst.data_mut().iter_mut().zip(src.data()) {
                *d += tau * (v - *d);
            }
        }
        Ok(())
    }

    /// Copies the values of `source` into `target` (a hard update, e.g. to initialize a target
    /// network).
    pub fn copy_values(&mut self, target: &[ParamId], source: &[ParamId]) -> Result<()> {
        self.polyak_update(target, source, 1.0)
    }

    fn check_same_shape(&self, op: &'static str, a: ParamId, b: ParamId) -> Result<()> {
        let (sa, sb) = (self.values[a.0].shape(), self.values[b.0].shape());
        if sa != sb {
            return Err(TensorError::Param {
                name: format!("{} / {}", self.names[a.0], self.names[b.0]),
                reason: format!(
                    "{op}: shapes {} and {} differ",
                    Shape(sa.0, sa.1),
                    Shape(sb.0, sb.1)
                ),
            });
        }
        Ok(())
    }
}

/// Gradients of every parameter of a store, accumulated by `Tape::backward`.
#[derive(Clone, Debug)]
pub struct Gradients {
    grads: Vec<Tensor>,
}

impl Gradients {
    /// Zero gradients shaped like every parameter of `store`.
    pub fn new(store: &ParamStore) -> Self {
        Self {
            grads: store
                .values
                .iter()
                .map(|v| Tensor::zeros(v.rows(), v.cols()))
                .collect(),
        }
    }

    /// Number of parameters covered.
    pub fn len(&self) -> usize {
        self.grads.len()
    }

    /// Whether no parameter is covered.
    pub fn is_empty(&self) -> bool {
        self.grads.is_empty()
    }

    /// Gradient of `id`.
    pub fn get(&self, id: ParamId) -> &Tensor {
        &self.grads[id.0]
    }

    /// Gradient of `id`, mutable.
    pub fn get_mut(&mut self, id: ParamId) -> &mut Tensor {
        &mut self.grads[id.0]
    }

    /// Sets every gradient to zero (call between steps; backward accumulates).
    pub fn zero(&mut self) {
        for g in &mut self.grads {
            g.fill_zero();
        }
    }

    /// Adds `other`'s gradients into these, parameter by parameter (data-parallel shards of
    /// one batch, summed in a fixed order), the parameters shared out over rayon's pool.
    /// Both must cover the same store.
    pub fn add_assign(&mut self, other: &Gradients) -> Result<()> {
        if self.grads.len() != other.grads.len() {
            return Err(TensorError::Invalid {
                op: "Gradients::add_assign",
                reason: format!(
                    "{} parameters against {}",
                    self.grads.len(),
                    other.grads.len()
                ),
            });
        }
        for (k, (g, o)) in self.grads.iter_mut().zip(&other.grads).enumerate() {
            if g.shape() != o.shape() {
                return Err(TensorError::Invalid {
                    op: "Gradients::add_assign",
                    reason: format!(
                        "parameter {k}: {} against {}",
                        Shape(g.rows(), g.cols()),
                        Shape(o.rows(), o.cols())
                    ),
                });
            }
        }
        self.grads
            .par_iter_mut()
            .zip(&other.grads)
            .for_each(|(g, o)| {
                for (x, &y) in g.data_mut().iter_mut().zip(o.data()) {
                    *x += y;
                }
            });
        Ok(())
    }

    /// Euclidean norm over the gradients of `ids` taken together (accumulated in f64). Each
    /// parameter's sum of squares is one sequential sum, the parameters shared out over
    /// rayon's pool; their sums are then added in the order of `ids`, so the result does
    /// not depend on the thread count.
    pub fn global_norm(&self, ids: &[ParamId]) -> f32 {
        let per_param: Vec<f64> = ids
            .par_iter()
            .map(|id| {
                self.grads[id.0]
                    .data()
                    .iter()
                    .map(|&g| (g as f64) * (g as f64))
                    .sum::<f64>()
            })
            .collect();
        let sq: f64 = per_param.iter().sum();
        sq.sqrt() as f32
    }

    /// Global-norm clipping: if the joint norm of `ids` exceeds `max_norm`, scales them by
    /// `max_norm / (norm + 1e-6)` (the PyTorch rule). Returns the norm before clipping.
    pub fn clip_global_norm(&mut self, ids: &[ParamId], max_norm: f32) -> f32 {
        let norm = self.global_norm(ids);
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            let mut chosen = vec![false; self.grads.len()];
            for id in ids {
                chosen[id.0] = true;
            }
            self.grads
                .par_iter_mut()
                .zip(chosen)
                .filter(|(_, c)| *c)
                .for_each(|(g, _)| g.data_mut().iter_mut().for_each(|g| *g *= coef));
        }
        norm
    }

    pub(crate) fn slice_mut(&mut self, id: ParamId) -> &mut [f32] {
        self.grads[id.0].data_mut()
    }
}

/// The module convention: a model lists the ids of its parameters (recursively through its
/// sub-modules), so optimizers and target networks can be built over any part of it.
pub trait Module {
    /// Appends the ids of every parameter of this module to `out`.
    fn collect_params(&self, out: &mut Vec<ParamId>);

    /// The ids of every parameter of this module.
    fn params(&self) -> Vec<ParamId> {
        let mut out = Vec::new();
        self.collect_params(&mut out);
        out
    }
}

/// Joins a module path and a child name with a dot (`join("basis", "layer0")`).
pub fn join(prefix: &str, child: &str) -> String {
    if prefix.is_empty() {
        child.to_string()
    } else {
        format!("{prefix}.{child}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradients_add_parameter_by_parameter_and_refuse_another_store() {
        let mut s = ParamStore::new();
        let a = s.add("a", Tensor::zeros(1, 2)).unwrap();
        let b = s.add("b", Tensor::zeros(2, 1)).unwrap();
        let (mut g, mut h) = (Gradients::new(&s), Gradients::new(&s));
        g.get_mut(a).data_mut().copy_from_slice(&[1.0, 2.0]);
        h.get_mut(a).data_mut().copy_from_slice(&[0.5, -4.0]);
        h.get_mut(b).data_mut().copy_from_slice(&[3.0, 7.0]);
        g.add_assign(&h).unwrap();
        assert_eq!(g.get(a).data(), &[1.5, -2.0]);
        assert_eq!(g.get(b).data(), &[3.0, 7.0]);
        let mut other = ParamStore::new();
        other.add("a", Tensor::zeros(1, 2)).unwrap();
        assert!(g.add_assign(&Gradients::new(&other)).is_err());
        other.add("b", Tensor::zeros(1, 2)).unwrap();
        let err = g
            .add_assign(&Gradients::new(&other))
            .unwrap_err()
            .to_string();
        assert!(err.contains("parameter 1"), "{err}");
    }

    #[test]
    fn duplicate_names_are_rejected() {
        let mut s = ParamStore::new();
        s.add("a.w", Tensor::zeros(1, 1)).unwrap();
        let err = s.add("a.w", Tensor::zeros(1, 1)).unwrap_err();
        assert_eq!(err.to_string(), "parameter `a.w`: registered twice");
    }

    #[test]
    fn prefix_selection_respects_path_boundaries() {
        let mut s = ParamStore::new();
        let a = s.add("value.layer0.weight", Tensor::zeros(1, 1)).unwrap();
        let _b = s
            .add("value_target.layer0.weight", Tensor::zeros(1, 1))
            .unwrap();
        assert_eq!(s.ids_with_prefix("value"), vec![a]);
    }

    #[test]
    fn polyak_moves_target_towards_source() {
        let mut s = ParamStore::new();
        let t = s.add("t", Tensor::full(1, 2, 0.0)).unwrap();
        let o = s.add("o", Tensor::full(1, 2, 1.0)).unwrap();
        s.polyak_update(&[t], &[o], 0.01).unwrap();
        assert_eq!(s.get(t).data(), &[0.01, 0.01]);
        s.copy_values(&[t], &[o]).unwrap();
        assert_eq!(s.get(t).data(), &[1.0, 1.0]);
        let bad = s.add("bad", Tensor::zeros(2, 2)).unwrap();
        assert!(s.polyak_update(&[bad], &[o], 0.5).is_err());
    }

    #[test]
    fn clipping_scales_to_max_norm() {
        let mut s = ParamStore::new();
        let a = s.add("a", Tensor::zeros(1, 2)).unwrap();
        let mut g = Gradients::new(&s);
        g.get_mut(a).data_mut().copy_from_slice(&[3.0, 4.0]);
        let n = g.clip_global_norm(&[a], 1.0);
        assert_eq!(n, 5.0);
        assert!((g.global_norm(&[a]) - 1.0).abs() < 1e-5);
        let n2 = g.clip_global_norm(&[a], 10.0);
        assert!((n2 - 1.0).abs() < 1e-5);
        assert!((g.global_norm(&[a]) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn clipping_a_subset_leaves_the_rest_and_sums_in_id_order() {
        let mut s = ParamStore::new();
        let ids: Vec<_> = (0..40)
            .map(|k| s.add(format!("p{k}"), Tensor::zeros(3, 7)).unwrap())
            .collect();
        let mut g = Gradients::new(&s);
        for (k, &id) in ids.iter().enumerate() {
            for (i, v) in g.get_mut(id).data_mut().iter_mut().enumerate() {
                *v = ((k * 31 + i) as f32 * 0.71).sin() * (1 + k % 5) as f32;
            }
        }
        let chosen: Vec<_> = ids.iter().copied().step_by(3).collect();
        let sequential: f64 = chosen
            .iter()
            .map(|id| {
                g.get(*id)
                    .data()
                    .iter()
                    .map(|&v| (v as f64) * (v as f64))
                    .sum::<f64>()
            })
            .sum();
        assert_eq!(
            g.global_norm(&chosen).to_bits(),
            (sequential.sqrt() as f32).to_bits()
        );
        let before = g.get(ids[1]).data().to_vec();
        g.clip_global_norm(&chosen, 1.0);
        assert!((g.global_norm(&chosen) - 1.0).abs() < 1e-5);
        assert_eq!(g.get(ids[1]).data(), &before[..]);
    }
}
