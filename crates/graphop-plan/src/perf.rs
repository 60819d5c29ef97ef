//! The timed unit of `docs/reference-workload.md`'s "Planning step" on GraphOp-WM: one MPPI decision
//! (horizon 3, 6 iterations, 512 samples, 64 elites, 24 policy samples, warm-started from
//! the previous call) from one current observation, through [`WorldModelPlanner`]. The
//! morphology is prepared once at construction (once per episode, as fixed there); every
//! [`BoundPlanStep::plan`] encodes the observation, rolls the policy prior and runs the
//! 6 × 3 batched candidate steps and 6 terminal values. Used by `cargo xtask perf plan`.
//!
//! [`PlanStepWorkload::flops`] is the matrix-product FLOPs of one call as GraphOp-WM's dense
//! layers record them (`graphop_wm::flops`), counted once at construction on a
//! single-worker replay of a call; [`plan_call_flops`] is the same count written out
//! analytically, and a test keeps the two together.

use crate::config::MppiConfig;
use crate::error::PlanError;
use crate::mppi::{Mppi, Plan, PlanOptions, WarmStart};
use crate::wm_parallel::ParallelWorldModelPlanner;
use crate::wm_planner::WorldModelPlanner;
use graphop_tensor::Tensor;
use graphop_tensor::profile::OpProfile;
use graphop_wm::flops::{DenseLayer, FlopCount};
use graphop_wm::graph_input::FamilyTopology;
use graphop_wm::{GraphOpWm, MorphologyBatch, ObservationBatch, WmConfig, WmError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Matrix-product FLOPs of one planning call of `mppi` on a graph of `family` under `cfg`.
///
/// Only matrix products count (`2·m·k·n` each; LayerNorm, Mish, softmax, SimNorm, gathers
/// and the sampling do not). Per graph (N nodes, E joints, A actuators, d latent, h hidden,
/// s small hidden, r rank), with `lin(rows, in, out) = 2·rows·in·out` summed over an MLP's
/// layers:
/// - readout: keys and values `2·lin(N, d, d)`, scores and pooling `2·2·N·d`;
/// - step (as `WorldModel::step` runs it: one readout shared by the transition and the
///   reward): readout, `z_e` `lin(A, 2d + P_e, d)`, reward global `2d → h → 1`, nodes
///   `N × (d → s → 1)`, actuators `A × (d + 1 → s → 1)`; basis `N × (d + x_e + T → h → d)`, gates
///   `N × (d → s → 1)`, `E × (2d + x_e → s → 1)`, `d → s → r`, and the operator's low-rank
///   products `Uᵀ B̄` and `U (·)` (`2·2·N·r·d`; its diagonal and graph terms are elementwise
///   or gathers, not counted);
/// - terminal value `V`: readout, `2d → h → 1`; policy: readout, `A × (4d + P_e → h → 2)`;
/// - encode (one graph per call): `N × (x_v + x_e + T → h → d)`.
///
/// One call is the encode, `H` policy evaluations and `H − 1` steps on the `P` prior
/// samples, and per iteration `H` steps and one terminal value on all `S` samples.
pub fn plan_call_flops(cfg: &WmConfig, family: &FamilyTopology, mppi: &MppiConfig) -> f64 {
    let (n, e, a) = (
        family.n_nodes() as f64,
        family.n_joints() as f64,
        family.n_actuators() as f64,
    );
    let (d, h, s, r) = (
        cfg.latent_dim as f64,
        cfg.hidden_dim as f64,
        cfg.small_hidden_dim as f64,
        cfg.rank as f64,
    );
    let dims = &cfg.dims;
    let (xv, xe, pe, t) = (
        dims.node_dynamic as f64,
        dims.edge_dynamic as f64,
        dims.edge_static as f64,
        dims.body_types as f64,
    );
    let lin = |rows: f64, i: f64, o: f64| 2.0 * rows * i * o;
    let mlp1 = |rows: f64, i: f64, hid: f64, o: f64| lin(rows, i, hid) + lin(rows, hid, o);
    let readout = 2.0 * lin(n, d, d) + 2.0 * 2.0 * n * d;
    let reward = lin(a, 2.0 * d + pe, d)
        + mlp1(1.0, 2.0 * d, h, 1.0)
        + mlp1(n, d, s, 1.0)
        + mlp1(a, d + 1.0, s, 1.0);
    let next = readout
        + mlp1(n, d + xe + t, h, d)
        + mlp1(n, d, s, 1.0)
        + mlp1(e, 2.0 * d + xe, s, 1.0)
        + mlp1(1.0, d, s, r)
        + 2.0 * 2.0 * n * r * d;
    let step = reward + next;
    let value = readout + mlp1(1.0, 2.0 * d, h, 1.0);
    let policy = readout + mlp1(a, 4.0 * d + pe, h, 2.0);
    let encode = mlp1(n, xv + xe + t, h, d);
    let (hz, it, samples, prior) = (
        mppi.horizon as f64,
        mppi.iterations as f64,
        mppi.samples as f64,
        mppi.policy_samples as f64,
    );
    encode + prior * (hz * policy + (hz - 1.0) * step) + it * samples * (hz * step + value)
}

/// A GraphOp-WM, one random graph of a family bound to it, one observation and a planner,
/// ready to time planning calls.
pub struct PlanStepWorkload {
    model: GraphOpWm,
    morphology: MorphologyBatch,
    observation: ObservationBatch,
    mppi: Mppi,
    warm: WarmStart,
    flops: f64,
    layers: Vec<DenseLayer>,
}

impl PlanStepWorkload {
    /// Model `cfg` (initialized from `seed`), a graph of `family` with seeded random static
    /// attributes and observation, and the planner `mppi` seeded with `seed`.
    pub fn new(
        cfg: WmConfig,
        family: &FamilyTopology,
        mppi: MppiConfig,
        seed: u64,
    ) -> Result<Self, PlanError> {
        let wm = |e: WmError| PlanError::model("workload setup", e);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut u = |r: usize, c: usize| Tensor::uniform(r, c, -1.0, 1.0, &mut rng);
        let (n, e) = (family.n_nodes(), family.n_joints());
        let morphology = MorphologyBatch::new(
            family.clone(),
            1,
            u(n, cfg.dims.node_static),
            u(e, cfg.dims.edge_static),
        )
        .map_err(wm)?;
        let observation = ObservationBatch {
            node_features: u(n, cfg.dims.node_dynamic),
            joint_state: u(e, 2),
            flat: None,
        };
        let mut model = GraphOpWm::new(cfg, seed).map_err(wm)?;
        let count = counted_call_flops(&mut model, &morphology, &observation, &mppi, seed)?;
        Ok(Self {
            model,
            morphology,
            observation,
            mppi: Mppi::new(mppi, seed)?,
            warm: WarmStart::new(),
            flops: count.forward,
            layers: count.layers,
        })
    }

    /// `docs/reference-workload.md`'s planning step on `family` with the `ref` model.
    pub fn reference(family: &FamilyTopology, seed: u64) -> Result<Self, PlanError> {
        Self::new(WmConfig::reference(), family, MppiConfig::reference(), seed)
    }

    /// The episode-level binding (outside the timed step): prepares the morphology and
    /// repeats its context for the planner's batch sizes; with `workers > 1` the candidates
    /// are split over that many model copies ([`ParallelWorldModelPlanner`], rayon's global
    /// pool), otherwise one [`WorldModelPlanner`] plans them in one batch.
    pub fn bind(&mut self, workers: usize) -> Result<BoundPlanStep<'_>, PlanError> {
        let prepare = |e| PlanError::model("prepare", e);
        let c = self.mppi.config();
        let planner = if workers > 1 {
            Adapter::Parallel(
                ParallelWorldModelPlanner::new(
                    &self.model,
                    &self.morphology,
                    c.samples,
                    c.policy_samples,
                    workers,
                )
                .map_err(prepare)?,
            )
        } else {
            Adapter::Single(
                WorldModelPlanner::for_config(&mut self.model, &self.morphology, c)
                    .map_err(prepare)?,
            )
        };
        Ok(BoundPlanStep {
            planner,
            observation: &self.observation,
            mppi: &mut self.mppi,
            warm: &mut self.warm,
        })
    }

    /// Matrix-product FLOPs of one planning call, as the model's dense layers record them.
    pub fn flops(&self) -> f64 {
        self.flops
    }

    /// One planning call on a single-worker planner of its own (as for the FLOP count: the
    /// timed workload is untouched) under [`graphop_tensor::profile`], with its wall time in
    /// seconds.
    pub fn profile_call(&mut self) -> Result<(OpProfile, f64), PlanError> {
        let mut planner =
            WorldModelPlanner::for_config(&mut self.model, &self.morphology, self.mppi.config())
                .map_err(|e| PlanError::model("prepare", e))?;
        let mut replay = Mppi::new(self.mppi.config().clone(), 0)?;
        let mut warm = WarmStart::new();
        let options = PlanOptions::eval();
        // One untimed call warms the buffers, as in the timed runs.
        replay.plan(&mut planner, &self.observation, &mut warm, &options)?;
        let start = std::time::Instant::now();
        let (plan, prof) = graphop_tensor::profile::profile(|| {
            replay.plan(&mut planner, &self.observation, &mut warm, &options)
        });
        let wall = start.elapsed().as_secs_f64();
        plan?;
        Ok((prof, wall))
    }

    /// The dense layers of one planning call in the order the single-worker replay recorded
    /// them (`rows` are all candidates at once; no backward products).
    pub fn dense_layers(&self) -> &[DenseLayer] {
        &self.layers
    }
}

/// The dense-layer FLOPs of one planning call (`graphop_wm::flops`), recorded on a
/// single-worker planner (the count is thread-local; the work does not depend on the
/// number of workers) with its own planner state, so the timed workload is untouched.
fn counted_call_flops(
    model: &mut GraphOpWm,
    morphology: &MorphologyBatch,
    observation: &ObservationBatch,
    mppi: &MppiConfig,
    seed: u64,
) -> Result<FlopCount, PlanError> {
    let mut planner = WorldModelPlanner::for_config(model, morphology, mppi)
        .map_err(|e| PlanError::model("prepare", e))?;
    let mut replay = Mppi::new(mppi.clone(), seed)?;
    let mut warm = WarmStart::new();
    let (plan, count) = graphop_wm::flops::count(|| {
        replay.plan(&mut planner, observation, &mut warm, &PlanOptions::eval())
    });
    plan?;
    Ok(count)
}

/// A [`PlanStepWorkload`] bound for an episode: [`BoundPlanStep::plan`] is the timed unit.
pub struct BoundPlanStep<'w> {
    planner: Adapter<'w>,
    observation: &'w ObservationBatch,
    mppi: &'w mut Mppi,
    warm: &'w mut WarmStart,
}

impl BoundPlanStep<'_> {
    /// One planning call from the current observation, warm-started from the previous one.
    pub fn plan(&mut self) -> Result<Plan, PlanError> {
        let options = PlanOptions::eval();
        match &mut self.planner {
            Adapter::Single(p) => self.mppi.plan(p, self.observation, self.warm, &options),
            Adapter::Parallel(p) => self.mppi.plan(p, self.observation, self.warm, &options),
        }
    }
}

/// The adapter a [`BoundPlanStep`] plans through.
enum Adapter<'w> {
    Single(WorldModelPlanner<'w, GraphOpWm>),
    Parallel(ParallelWorldModelPlanner<GraphOpWm>),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The count the layers record on a reference call and the analytic formula agree
    /// within 1 % (recorded / analytic = 0.993 on both families when this test was written).
    #[test]
    fn the_recorded_flops_match_the_analytic_count() {
        for family in [FamilyTopology::hopper(), FamilyTopology::half_cheetah()] {
            let w = PlanStepWorkload::reference(&family, 0).unwrap();
            let analytic =
                plan_call_flops(&WmConfig::reference(), &family, &MppiConfig::reference());
            let ratio = w.flops() / analytic;
            assert!((ratio - 1.0).abs() < 0.01, "recorded / analytic = {ratio}");
        }
    }

    #[test]
    fn the_flop_count_follows_the_candidate_work() {
        let cfg = WmConfig::reference();
        let m = MppiConfig::reference();
        let hopper = plan_call_flops(&cfg, &FamilyTopology::hopper(), &m);
        let cheetah = plan_call_flops(&cfg, &FamilyTopology::half_cheetah(), &m);
        // About 0.5 MFLOP per Hopper candidate step, 6 · 512 · 3 of them.
        assert!((4.0e9..6.0e9).contains(&hopper), "{hopper}");
        assert!(
            cheetah > 1.5 * hopper && cheetah < 2.0 * hopper,
            "{cheetah}"
        );
        let double = MppiConfig {
            samples: 1024,
            ..m.clone()
        };
        let more = plan_call_flops(&cfg, &FamilyTopology::hopper(), &double);
        assert!((more / hopper - 2.0).abs() < 0.01, "{more}");
    }

    #[test]
    fn the_workload_plans_on_both_families() {
        let cfg = WmConfig::tiny();
        let m = MppiConfig {
            iterations: 2,
            samples: 16,
            elites: 4,
            policy_samples: 2,
            ..MppiConfig::reference()
        };
        for (family, a) in [
            (FamilyTopology::hopper(), 3),
            (FamilyTopology::half_cheetah(), 6),
        ] {
            let mut w = PlanStepWorkload::new(cfg.clone(), &family, m.clone(), 1).unwrap();
            for workers in [1, 2] {
                let mut bound = w.bind(workers).unwrap();
                assert_eq!(bound.plan().unwrap().action.len(), a);
                assert_eq!(bound.plan().unwrap().mean.len(), 3 * a);
            }
        }
    }
}
