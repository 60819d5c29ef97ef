//! The timed unit of the reference workload's training step (`docs/reference-workload.md`), on seeded synthetic data of the
//! right shapes: 256 segments of 4 observations and 3 actions plus 64 paired segments, the
//! full loss, one backward pass, gradient clipping at 20, one Adam step (lr 3e-4) and the
//! soft update of V̄ (τ = 0.01). Used by the criterion bench and `cargo xtask perf train`.

use crate::config::WmConfig;
use crate::data_parallel::DataParallel;
use crate::error::Result;
use crate::flops::FlopCount;
use crate::graph_input::FamilyTopology;
use crate::loss::{LossOptions, TrainingBatch, TrainingPairs};
use crate::model::GraphOpWm;
use crate::world_model::MorphologyBatch;
use graphop_tensor::profile::{self, OpProfile};
use graphop_tensor::{Adam, AdamConfig, Gradients, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A random training batch of `graphs` segments of horizon `h` on `family`.
pub fn synthetic_batch(
    cfg: &WmConfig,
    family: &FamilyTopology,
    graphs: usize,
    h: usize,
    seed: u64,
) -> Result<TrainingBatch> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = |r: usize, c: usize| Tensor::uniform(r, c, -1.0, 1.0, &mut rng);
    let (n, e, a) = (family.n_nodes(), family.n_joints(), family.n_actuators());
    let od = cfg.observation_dim(e);
    let morphology = MorphologyBatch::new(
        family.clone(),
        graphs,
        u(graphs * n, cfg.dims.node_static),
        u(graphs * e, cfg.dims.edge_static),
    )?;
    Ok(TrainingBatch {
        morphology,
        node_features: (0..=h)
            .map(|_| u(graphs * n, cfg.dims.node_dynamic))
            .collect(),
        joint_state: (0..=h).map(|_| u(graphs * e, 2)).collect(),
        actions: (0..h).map(|_| u(graphs * a, 1)).collect(),
        rewards: (0..h).map(|_| u(graphs, 1)).collect(),
        terminated: (0..h).map(|_| Tensor::zeros(graphs, 1)).collect(),
        observations: (0..=h).map(|_| u(graphs, od)).collect(),
    })
}

/// Data-parallel shards of the timed step: the trainer's default
/// ([`crate::trainer::DEFAULT_SHARDS`]), the batch's two halves on rayon's pool.
pub const REFERENCE_SHARDS: usize = crate::trainer::DEFAULT_SHARDS;

/// The reference training step, ready to be timed.
pub struct TrainStepWorkload {
    model: GraphOpWm,
    opt: Adam,
    grads: Gradients,
    shards: DataParallel,
    batch: TrainingBatch,
    pairs: TrainingPairs,
    step: u64,
}

impl TrainStepWorkload {
    /// `batch` segments and `paired` pairs of horizon 3 on `family` with model config `cfg`.
    pub fn new(
        cfg: WmConfig,
        family: &FamilyTopology,
        batch: usize,
        paired: usize,
        seed: u64,
    ) -> Result<Self> {
        let model = GraphOpWm::new(cfg.clone(), seed)?;
        let opt = Adam::new(
            AdamConfig::adam(3e-4),
            model.params(),
            model.trained_params(),
        )?;
        let grads = Gradients::new(model.params());
        let first = synthetic_batch(&cfg, family, paired, 3, seed + 2)?;
        let mut second = synthetic_batch(&cfg, family, paired, 3, seed + 3)?;
        // Same start pose (joint state) and actions: the paired loss refuses unaligned pairs.
        second.actions = first.actions.clone();
        second.joint_state[0] = first.joint_state[0].clone();
        Ok(Self {
            batch: synthetic_batch(&cfg, family, batch, 3, seed + 1)?,
            pairs: TrainingPairs { first, second },
            shards: DataParallel::new(model.params(), REFERENCE_SHARDS)?,
            model,
            opt,
            grads,
            step: 0,
        })
    }

    /// the reference workload on `family` (256 segments, 64 pairs, the `ref` model on
    /// graphop-morph's feature widths).
    pub fn reference(family: &FamilyTopology) -> Result<Self> {
        Self::new(WmConfig::reference_on_schema(4), family, 256, 64, 0)
    }

    /// One training step; returns the total loss.
    pub fn step(&mut self) -> Result<f32> {
        self.grads.zero();
        let opts = LossOptions {
            q_scale: 1.0,
            noise_seed: self.step,
            first_segment: 0,
        };
        let total = self
            .shards
            .loss_and_gradients(
                &self.model,
                &self.batch,
                Some(&self.pairs),
                &opts,
                &mut self.grads,
            )?
            .terms
            .total;
        let ids = self.opt.params().to_vec();
        profile::section("gradient clipping", || {
            self.grads.clip_global_norm(&ids, 20.0)
        });
        profile::section("optimizer (Adam)", || {
            self.opt.step(self.model.params_mut(), &self.grads)
        })?;
        profile::section("soft update of the target V", || {
            self.model.update_target(0.01)
        })?;
        self.step += 1;
        Ok(total)
    }

    /// One training step with the dense layers' FLOPs counted ([`crate::flops`]).
    pub fn step_counted(&mut self) -> Result<(f32, FlopCount)> {
        let (loss, count) = crate::flops::count(|| self.step());
        Ok((loss?, count))
    }

    /// One training step under [`graphop_tensor::profile`] (the shards' time summed over
    /// their threads).
    pub fn step_profiled(&mut self) -> Result<(f32, OpProfile)> {
        let (loss, p) = profile::profile(|| self.step());
        Ok((loss?, p))
    }

    /// The model (for parameter counts).
    pub fn model(&self) -> &GraphOpWm {
        &self.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_workload_steps_on_both_families() {
        for family in [FamilyTopology::hopper(), FamilyTopology::half_cheetah()] {
            let cfg = WmConfig {
                dims: crate::config::FeatureDims::morph_schema(4),
                ..WmConfig::tiny()
            };
            let mut w = TrainStepWorkload::new(cfg, &family, 6, 2, 1).unwrap();
            let a = w.step().unwrap();
            let (b, flops) = w.step_counted().unwrap();
            assert!(a.is_finite() && b.is_finite() && a != b);
            assert!(flops.forward > 0.0 && flops.backward > flops.forward);
        }
    }

    #[test]
    fn the_reference_step_counts_the_dense_layers_analytically() {
        // The encoder of the gradient rollout alone: 256·4 rows through
        // [14 + 3 + 4] → 128 → 64 costs 2·1024·(21·128 + 128·64) forward FLOPs; the whole
        // step is a sum of such terms, so it is a multiple of 2·rows and far above the encoder.
        let mut w = TrainStepWorkload::reference(&FamilyTopology::hopper()).unwrap();
        let (_, f) = w.step_counted().unwrap();
        let encoder = 2.0 * 1024.0 * (21.0 * 128.0 + 128.0 * 64.0);
        assert!(f.forward > 10.0 * encoder, "{f:?}");
        assert_eq!(f.forward % 2.0, 0.0);
        let (_, again) = w.step_counted().unwrap();
        assert_eq!(f, again, "the count depends on shapes only");
    }
}
