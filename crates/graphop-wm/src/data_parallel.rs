//! Data-parallel gradients of Eq. (total_loss): a training batch split into `S` equal
//! shards of consecutive segments (and its paired batch into `S` equal shards of pairs),
//! each shard's objective recorded and differentiated on its own tape and workspace, in
//! parallel on rayon's pool, and the gradients summed in shard order.
//!
//! Every term of the objective is a mean over segments (or over pairs), so with equal
//! shards `L = (1/S) Σ_s L_s` and `∇L = (1/S) Σ_s ∇L_s`: the step is the full-batch step up
//! to floating-point rounding (`sharded_gradients_equal_the_full_batch`). The policy noise
//! of a shard is its segments' rows of the full batch's draw ([`LossOptions::first_segment`]).
//! Results depend on `S`, never on the number of threads: the shards are fixed by the
//! configuration and summed in a fixed order.

use crate::error::{Result, WmError};
use crate::flops::{self, FlopCount};
use crate::loss::{LossOptions, LossTerms, TrainingBatch, TrainingPairs};
use crate::trainer::Trainable;
use crate::world_model::MorphologyBatch;
use graphop_tensor::profile::{self, OpProfile};
use graphop_tensor::{Gradients, ParamStore, Tape, Tensor, Workspace};
use rayon::prelude::*;
use std::borrow::Cow;

/// Rows `[first, first + count)` of `t`.
fn rows(t: &Tensor, first: usize, count: usize) -> Tensor {
    let c = t.cols();
    Tensor::from_slice(count, c, &t.data()[first * c..(first + count) * c])
        .expect("a row range of a tensor fills its shape")
}

impl MorphologyBatch {
    /// Graphs `[first, first + count)`.
    pub fn graph_range(&self, first: usize, count: usize) -> Result<Self> {
        let (n, e) = (self.family().n_nodes(), self.family().n_joints());
        MorphologyBatch::new(
            self.family().clone(),
            count,
            rows(self.node_attributes(), first * n, count * n),
            rows(self.edge_attributes(), first * e, count * e),
        )
    }
}

impl TrainingBatch {
    /// Segments `[first, first + count)`.
    pub fn segment_range(&self, first: usize, count: usize) -> Result<Self> {
        let f = self.morphology.family();
        let (n, e, a) = (f.n_nodes(), f.n_joints(), f.n_actuators());
        let per = |ts: &[Tensor], k: usize| -> Vec<Tensor> {
            ts.iter().map(|t| rows(t, first * k, count * k)).collect()
        };
        Ok(Self {
            morphology: self.morphology.graph_range(first, count)?,
            node_features: per(&self.node_features, n),
            joint_state: per(&self.joint_state, e),
            actions: per(&self.actions, a),
            rewards: per(&self.rewards, 1),
            terminated: per(&self.terminated, 1),
            observations: per(&self.observations, 1),
        })
    }
}

impl LossTerms {
    /// The field-by-field mean of equal shards' terms.
    fn mean(parts: &[LossTerms]) -> Self {
        let w = 1.0 / parts.len() as f32;
        let mut t = LossTerms::default();
        for p in parts {
            t.total += w * p.total;
            t.dynamics += w * p.dynamics;
            t.observation += w * p.observation;
            t.decode += w * p.decode;
            t.reward += w * p.reward;
            t.value += w * p.value;
            t.q += w * p.q;
            t.pair += w * p.pair;
            t.op += w * p.op;
            t.policy += w * p.policy;
            t.operator.add_scaled(&p.operator, w);
        }
        t
    }
}

/// One shard's gradient buffers and tape workspace, kept between steps so that a warmed-up
/// step allocates no new buffers.
struct Shard {
    ws: Workspace,
    grads: Gradients,
}

/// What [`DataParallel::loss_and_gradients`] computed.
#[derive(Clone, Debug)]
pub struct ShardedLoss {
    /// The full batch's loss terms (the mean of the shards' terms).
    pub terms: LossTerms,
    /// The policy's ensemble-mean Q at t = 0 of every segment, in batch order.
    pub policy_q_t0: Vec<f32>,
}

/// Gradients of a batch's objective over `S` shards (module doc).
pub struct DataParallel {
    shards: Vec<Shard>,
}

impl DataParallel {
    /// `shards` shards (at least 1) for models with parameters `params`.
    pub fn new(params: &ParamStore, shards: usize) -> Result<Self> {
        if shards == 0 {
            return Err(WmError::Config {
                field: "train.shards".into(),
                reason: "must be at least 1".into(),
            });
        }
        Ok(Self {
            shards: (0..shards)
                .map(|_| Shard {
                    ws: Workspace::new(),
                    grads: Gradients::new(params),
                })
                .collect(),
        })
    }

    /// Records `model`'s objective on every shard of `batch` (and `pairs`), and writes the
    /// full batch's gradient into `grads` (overwritten) unless the loss is not finite, in
    /// which case `grads` is left zeroed and the returned total is not finite. The batch
    /// (and the paired batch) must split into S equal shards.
    pub fn loss_and_gradients<M: Trainable>(
        &mut self,
        model: &M,
        batch: &TrainingBatch,
        pairs: Option<&TrainingPairs>,
        opts: &LossOptions,
        grads: &mut Gradients,
    ) -> Result<ShardedLoss> {
        let s = self.shards.len();
        let gs = shard_size(s, "segments of the batch", batch.graphs())?;
        let ps = pairs
            .map(|p| shard_size(s, "pairs of the paired batch", p.first.graphs()))
            .transpose()?;
        let weight = 1.0 / s as f32;
        let profiled = graphop_tensor::profile::is_active();
        let results = self
            .shards
            .par_iter_mut()
            .enumerate()
            .map(
                |(k, shard)| -> Result<(LossTerms, Vec<f32>, FlopCount, OpProfile)> {
                    let (part, part_pairs) = shard_of(batch, pairs, s, k, gs, ps)?;
                    let opts = LossOptions {
                        first_segment: opts.first_segment + k * gs,
                        ..*opts
                    };
                    shard.grads.zero();
                    // Counted on the worker's thread, added to the caller's count below.
                    // So is the profile, when the caller's thread runs one.
                    let ((out, count), prof) = profile::profile_if(profiled, || {
                        flops::count(|| -> Result<(LossTerms, Vec<f32>)> {
                            let mut tape = Tape::new(model.params(), &mut shard.ws);
                            let out = model.loss(&mut tape, &part, part_pairs.as_deref(), &opts)?;
                            if out.terms.total.is_finite() {
                                let scaled = tape.scale(out.total, weight)?;
                                tape.backward(scaled, &mut shard.grads)?;
                            }
                            Ok((out.terms, out.policy_q_t0))
                        })
                    });
                    let (terms, q0) = out?;
                    Ok((terms, q0, count, prof))
                },
            )
            .collect::<Vec<_>>();
        let mut parts = Vec::with_capacity(s);
        let mut policy_q_t0 = Vec::with_capacity(batch.graphs());
        for r in results {
            let (terms, q0, count, prof) = r?;
            flops::add(count);
            profile::add(prof);
            parts.push(terms);
            policy_q_t0.extend(q0);
        }
        let terms = LossTerms::mean(&parts);
        grads.zero();
        if terms.total.is_finite() {
            profile::section("shard gradient sum", || -> Result<()> {
                for shard in &self.shards {
                    grads.add_assign(&shard.grads)?;
                }
                Ok(())
            })?;
        }
        Ok(ShardedLoss { terms, policy_q_t0 })
    }
}

/// Segments (or pairs) per shard: `n / s`, refused unless `s` divides `n`.
fn shard_size(s: usize, what: &str, n: usize) -> Result<usize> {
    if !n.is_multiple_of(s) {
        return Err(WmError::Config {
            field: "train.shards".into(),
            reason: format!("{s} shards do not split the {n} {what} into equal parts"),
        });
    }
    Ok(n / s)
}

/// Shard `k` of `s`: `gs` consecutive segments of the batch and `ps` consecutive pairs of
/// the paired batch (borrowed, not copied, when one shard is the whole batch).
fn shard_of<'a>(
    batch: &'a TrainingBatch,
    pairs: Option<&'a TrainingPairs>,
    s: usize,
    k: usize,
    gs: usize,
    ps: Option<usize>,
) -> Result<(Cow<'a, TrainingBatch>, Option<Cow<'a, TrainingPairs>>)> {
    if s == 1 {
        return Ok((Cow::Borrowed(batch), pairs.map(Cow::Borrowed)));
    }
    let part_pairs = match (pairs, ps) {
        (Some(p), Some(ps)) => Some(Cow::Owned(TrainingPairs {
            first: p.first.segment_range(k * ps, ps)?,
            second: p.second.segment_range(k * ps, ps)?,
        })),
        _ => None,
    };
    Ok((Cow::Owned(batch.segment_range(k * gs, gs)?), part_pairs))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WmConfig;
    use crate::model::GraphOpWm;
    use crate::testutil::{training_batch, training_pairs};

    fn sharded(
        model: &GraphOpWm,
        shards: usize,
        batch: &TrainingBatch,
        p: &TrainingPairs,
    ) -> (ShardedLoss, Gradients) {
        let mut dp = DataParallel::new(model.params(), shards).unwrap();
        let mut grads = Gradients::new(model.params());
        let opts = LossOptions {
            q_scale: 1.7,
            noise_seed: 9,
            first_segment: 0,
        };
        let out = dp
            .loss_and_gradients(model, batch, Some(p), &opts, &mut grads)
            .unwrap();
        (out, grads)
    }

    /// Two and four shards give the one-shard (full-batch) loss terms, Q values and
    /// gradients of every parameter, to f32 rounding.
    #[test]
    fn sharded_gradients_equal_the_full_batch() {
        let cfg = WmConfig::tiny();
        let model = GraphOpWm::new(cfg.clone(), 3).unwrap();
        let batch = training_batch(&cfg, 8, 2, 7);
        let p = training_pairs(&cfg, 4, 2);
        let (full, g1) = sharded(&model, 1, &batch, &p);
        assert!(full.terms.policy != 0.0 && full.terms.pair != 0.0);
        for s in [2, 4] {
            let (out, gs) = sharded(&model, s, &batch, &p);
            let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * (1.0 + a.abs().max(b.abs()));
            let (a, b) = (full.terms, out.terms);
            for (name, x, y) in [
                ("total", a.total, b.total),
                ("dynamics", a.dynamics, b.dynamics),
                ("observation", a.observation, b.observation),
                ("decode", a.decode, b.decode),
                ("reward", a.reward, b.reward),
                ("value", a.value, b.value),
                ("q", a.q, b.q),
                ("pair", a.pair, b.pair),
                ("op", a.op, b.op),
                ("policy", a.policy, b.policy),
            ] {
                assert!(close(x, y), "{s} shards: {name} {x} vs {y}");
            }
            assert_eq!(full.policy_q_t0.len(), out.policy_q_t0.len());
            for (x, y) in full.policy_q_t0.iter().zip(&out.policy_q_t0) {
                assert!(close(*x, *y), "{s} shards: Q {x} vs {y}");
            }
            let mut nonzero = 0;
            for id in model.params().ids() {
                let (x, y) = (g1.get(id).data(), gs.get(id).data());
                let scale = x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                nonzero += usize::from(scale > 0.0);
                for (u, v) in x.iter().zip(y) {
                    assert!(
                        (u - v).abs() <= 1e-4 * (scale + 1e-3),
                        "{s} shards: {} {u} vs {v}",
                        model.params().name(id)
                    );
                }
            }
            assert!(
                nonzero > 10,
                "only {nonzero} parameters received a gradient"
            );
        }
    }

    /// Same shards, any thread count: the gradients are bit-identical.
    #[test]
    fn sharded_gradients_do_not_depend_on_the_thread_count() {
        let cfg = WmConfig::tiny();
        let model = GraphOpWm::new(cfg.clone(), 5).unwrap();
        let batch = training_batch(&cfg, 6, 2, 8);
        let p = training_pairs(&cfg, 2, 2);
        let bits = |threads: usize| -> Vec<u32> {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (_, g) = pool.install(|| sharded(&model, 2, &batch, &p));
            model
                .params()
                .ids()
                .into_iter()
                .flat_map(|id| {
                    g.get(id)
                        .data()
                        .iter()
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        assert_eq!(bits(1), bits(2));
    }

    #[test]
    fn uneven_shards_are_refused_naming_the_field() {
        let cfg = WmConfig::tiny();
        let model = GraphOpWm::new(cfg.clone(), 3).unwrap();
        let batch = training_batch(&cfg, 5, 2, 7);
        let mut dp = DataParallel::new(model.params(), 2).unwrap();
        let mut grads = Gradients::new(model.params());
        let err = dp
            .loss_and_gradients(&model, &batch, None, &LossOptions::default(), &mut grads)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("train.shards") && err.contains("5 segments"),
            "{err}"
        );
        assert!(DataParallel::new(model.params(), 0).is_err());
    }
}
