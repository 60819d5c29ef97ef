//! Planning returns (paper Sec. "Model-Based Control with Variable Graphs"; issue "Evaluation"
//! of graphop-plan): every trained model plans zero-shot with MPPI on morphologies of every
//! split it is evaluated on, in the real simulator with health termination on (gymnasium v5
//! semantics, episodes capped at `planning.max_steps`). A uniform-random policy plays the same
//! episodes (same variants, same reset seeds), and the oracle — MPPI through the true
//! simulator with the same budget — plays the first `oracle_episodes` of them on a few
//! variants, so that returns can be normalized between random (0) and oracle (1).
//!
//! Rows (`metrics.csv`, horizon column 0): per (variant, model, seed) one `return` row, the
//! mean undiscounted return over the variant's episodes, and one `episode_length` row, the
//! mean number of steps before termination or the cap. The random policy and the oracle get
//! their rows once per family, under the model names [`RANDOM`] and [`ORACLE`] and the
//! profile's first seed. Every random choice descends from the profile: reset seeds from
//! `planning.seed` and the variant id, planner streams from the training seed and the cell's
//! label, so the rows do not depend on the thread count; they are cached per cell by content
//! key like the evaluation rows.

use std::path::Path;

use crate::error::{Result, ResultExt as _};
use graphop_plan::{
    Controller, Episode, Mppi, MppiConfig, OracleController, PlanError, PlanOptions, UniformRandom,
    WarmStart, WorldModelPlanner, normalized_return, run_episodes,
};
use graphop_sim::{EDGE_FEATURE_DIM, Env, EnvConfig, LocomotionEnv, NODE_FEATURE_DIM, Observation};
use graphop_splits::{PreparedVariant, Split, SplitSet, Variant, sha256_hex};
use graphop_tensor::Tensor;
use graphop_wm::{MorphologyBatch, ObservationBatch, WorldModel};
use rayon::prelude::*;

use super::csv::Row;
use super::pipeline::{self, Built, Cell, FamilyData, derive_seed};
use super::profile::{PlanningSection, Profile};
use super::progress::{Counts, Work};

/// Model name of the uniform-random policy's rows.
pub const RANDOM: &str = "random";
/// Model name of the oracle's rows (MPPI through the true simulator).
pub const ORACLE: &str = "oracle";
/// Metric: mean undiscounted episode return of a variant.
pub const RETURN: &str = "return";
/// Metric: mean episode length (steps until termination or the cap) of a variant.
pub const EPISODE_LENGTH: &str = "episode_length";
/// Metric of [`normalized_returns`]: `(R − R_random) / (R_oracle − R_random)` per variant.
pub const RETURN_NORMALIZED: &str = "return_normalized";

/// The variants of `split` that are planned on: at most `max` of them, evenly spaced in
/// split-set order (0 keeps all).
pub fn planned_variants(set: &SplitSet, split: Split, max: usize) -> Vec<&Variant> {
    let members: Vec<&Variant> = set.split(split).collect();
    if max == 0 || members.len() <= max {
        return members;
    }
    (0..max).map(|i| members[i * members.len() / max]).collect()
}

/// The reset seeds of a variant's planning episodes (shared by every model, the random
/// policy and the oracle).
pub fn episode_seeds(planning: &PlanningSection, family: &str, variant: &str) -> Vec<u64> {
    (0..planning.episodes)
        .map(|e| derive_seed(planning.seed, &format!("episode/{family}/{variant}/{e}")))
        .collect()
}

/// gymnasium v5's environment (health termination on, reset noise on) with the episode cap.
fn env_config(planning: &PlanningSection) -> EnvConfig {
    EnvConfig {
        terminate_when_unhealthy: true,
        reset_noise: true,
        max_episode_steps: Some(planning.max_steps),
        features: true,
        // The models read the observation they were trained on (no contact forces).
        contact_forces_in_observation: false,
    }
}

/// One variant to play on: its compiled model, static graph and reset seeds.
struct Target {
    split: Split,
    id: String,
    mjcf_sha256: String,
    prepared: PreparedVariant,
    seeds: Vec<u64>,
}

impl Target {
    fn env(&self, data: &FamilyData, planning: &PlanningSection) -> Result<LocomotionEnv> {
        LocomotionEnv::new(data.task, self.prepared.model.clone(), env_config(planning))
            .with_context(|| format!("environment of variant {}", self.id))
    }
}

/// The planned variants of the splits accepted by `keep`, in split-set order.
fn targets(
    profile: &Profile,
    data: &FamilyData,
    keep: impl Fn(Split) -> bool,
) -> Result<Vec<Target>> {
    let p = &profile.planning;
    let mut out = Vec::new();
    for split in Split::ALL.into_iter().filter(|s| keep(*s)) {
        for v in planned_variants(&data.set, split, p.variants_per_split) {
            let prepared = PreparedVariant::new(&data.family_model, v)
                .with_context(|| format!("compiling variant {} of {}", v.id, data.family))?;
            out.push(Target {
                split,
                id: v.id.clone(),
                mjcf_sha256: prepared.info.mjcf_sha256.clone(),
                seeds: episode_seeds(p, &data.family, &v.id),
                prepared,
            });
        }
    }
    Ok(out)
}

/// The content of the targets for cache keys: ids and MJCF hashes.
fn targets_key(targets: &[Target]) -> String {
    targets
        .iter()
        .map(|t| format!("{}:{}:{};", t.split, t.id, t.mjcf_sha256))
        .collect()
}

/// The `[q, q̇]` columns of the simulator's joint-edge features, which the models read.
const JOINT_STATE_COLUMNS: usize = 2;

/// The environment's observation in the layout the models were trained on (graphop-splits'
/// segments: node features as recorded, the first two joint-edge columns, the gymnasium
/// vector), in single precision.
pub fn observation_batch(obs: &Observation) -> Result<ObservationBatch, PlanError> {
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let bad = |e: graphop_tensor::TensorError| PlanError::model("observation", e);
    let nodes = obs.nodes.len() / NODE_FEATURE_DIM;
    let joints: Vec<f32> = obs
        .edges
        .chunks_exact(EDGE_FEATURE_DIM)
        .flat_map(|e| e[..JOINT_STATE_COLUMNS].iter().map(|&x| x as f32))
        .collect();
    Ok(ObservationBatch {
        node_features: Tensor::from_vec(nodes, NODE_FEATURE_DIM, f32s(&obs.nodes)).map_err(bad)?,
        joint_state: Tensor::from_vec(
            obs.edges.len() / EDGE_FEATURE_DIM,
            JOINT_STATE_COLUMNS,
            joints,
        )
        .map_err(bad)?,
        flat: Some(Tensor::from_vec(1, obs.vector.len(), f32s(&obs.vector)).map_err(bad)?),
    })
}

/// MPPI through a learned world model bound to the episode's morphology, as a controller of
/// the real environment (evaluation mode: no exploration noise on the executed action).
pub struct WorldModelController<'m, M: WorldModel + ?Sized> {
    mppi: Mppi,
    planner: WorldModelPlanner<'m, M>,
    warm: WarmStart,
}

impl<'m, M: WorldModel + ?Sized> WorldModelController<'m, M> {
    /// Binds `model` to `morphology` (one graph) and plans with `config` from `seed`.
    pub fn new(
        model: &'m mut M,
        morphology: &MorphologyBatch,
        config: &MppiConfig,
        seed: u64,
    ) -> Result<Self, PlanError> {
        Ok(Self {
            mppi: Mppi::new(config.clone(), seed)?,
            planner: WorldModelPlanner::for_config(model, morphology, config)
                .map_err(|e| PlanError::model("prepare", e))?,
            warm: WarmStart::new(),
        })
    }

    /// Restarts the planner's random stream (one stream per episode).
    pub fn reseed(&mut self, seed: u64) {
        self.mppi.reseed(seed);
    }
}

impl<M: WorldModel + ?Sized> Controller<LocomotionEnv> for WorldModelController<'_, M> {
    fn begin_episode(&mut self, _env: &LocomotionEnv, _obs: &Observation) -> Result<(), PlanError> {
        self.warm.reset();
        Ok(())
    }

    fn act(
        &mut self,
        env: &LocomotionEnv,
        obs: &Observation,
        action: &mut [f64],
    ) -> Result<(), PlanError> {
        let batch = observation_batch(obs)?;
        let plan = self.mppi.plan(
            &mut self.planner,
            &batch,
            &mut self.warm,
            &PlanOptions::eval(),
        )?;
        if plan.action.len() != env.action_dim() || action.len() != env.action_dim() {
            return Err(PlanError::ModelOutput {
                what: "planned action",
                expected: env.action_dim(),
                got: plan.action.len(),
            });
        }
        for (a, &p) in action.iter_mut().zip(&plan.action) {
            *a = f64::from(p);
        }
        Ok(())
    }
}

/// Runs `episodes` one by one, each with the controller reseeded from `seed_of(e)`.
fn play<C: Controller<LocomotionEnv>>(
    env: &mut LocomotionEnv,
    controller: &mut C,
    seeds: &[u64],
    max_steps: usize,
    mut reseed: impl FnMut(&mut C, usize),
) -> Result<Vec<Episode>, PlanError> {
    let mut out = Vec::with_capacity(seeds.len());
    for (e, &s) in seeds.iter().enumerate() {
        reseed(controller, e);
        out.extend(run_episodes(env, controller, &[s], max_steps)?);
    }
    Ok(out)
}

/// The progress of planning on `variants` variants (stage `plan`).
fn variants_task(label: &str, variants: usize) -> Work {
    Work::start("plan", label, "variants", Counts::Own, variants as u64, 0)
}

/// The `return` and `episode_length` rows of one variant's episodes.
fn rows_of(
    data: &FamilyData,
    t: &Target,
    model: &str,
    seed: u64,
    episodes: &[Episode],
) -> Vec<Row> {
    #[allow(clippy::cast_precision_loss)] // a handful of episodes of at most 1000 steps
    let n = episodes.len() as f64;
    let mean_return = episodes.iter().map(|e| e.ret).sum::<f64>() / n;
    #[allow(clippy::cast_precision_loss)]
    let mean_length = episodes.iter().map(|e| e.length as f64).sum::<f64>() / n;
    [(RETURN, mean_return), (EPISODE_LENGTH, mean_length)]
        .into_iter()
        .map(|(metric, value)| Row {
            family: data.family.clone(),
            split: t.split.to_string(),
            variant: t.id.clone(),
            model: model.to_string(),
            seed,
            metric: metric.into(),
            horizon: 0,
            value,
        })
        .collect()
}

/// The planning rows of one trained cell (cached under `out/plan/<label>.csv`): its model
/// plans on the planned variants of every split trained on the cell's split.
pub fn plan_cell(
    profile: &Profile,
    cell: &Cell<'_>,
    out: &Path,
    timings: &mut super::Timings,
) -> Result<Vec<Row>> {
    let p = &profile.planning;
    if p.episodes == 0 {
        return Ok(Vec::new());
    }
    let label = cell.label();
    // A model with fixed input widths does not play a topology variant (the report's "n/a").
    let topology = cell.spec.kind.takes_new_topology();
    let targets = targets(profile, cell.data, |s| {
        s.training_split() == cell.training
            && cell.data.set.count(s) > 0
            && (topology || s != Split::Topology)
    })?;
    let path = out.join("plan").join(format!("{label}.csv"));
    let key = sha256_hex(&format!(
        "{}{}{}",
        cell.key(profile),
        serde_json::to_string(p).expect("planning serializes"),
        targets_key(&targets)
    ));
    if let Some(rows) = pipeline::cached_rows(&path, &key)? {
        tracing::info!(label, "planning reused");
        return Ok(rows);
    }
    let built = pipeline::trained_model(profile, cell, out, pipeline::Want::Loading, timings)?;
    let t0 = std::time::Instant::now();
    let shapes = pipeline::shapes(cell.data)?;
    let replicas = targets
        .iter()
        .map(|_| built.replica(cell.spec, &shapes))
        .collect::<Result<Vec<Built>>>()?;
    let task = variants_task(&label, targets.len());
    let per_target: Vec<Vec<Row>> = targets
        .par_iter()
        .zip(replicas)
        .map(|(t, mut replica)| -> Result<Vec<Row>> {
            let mut env = t.env(cell.data, p)?;
            let morphology = MorphologyBatch::from_static_graphs(&[&t.prepared.statics])?;
            let stream = |e: usize| derive_seed(cell.seed, &format!("plan/{label}/{}/{e}", t.id));
            let mut controller =
                WorldModelController::new(replica.world_model(), &morphology, &p.mppi, stream(0))?;
            let episodes = play(&mut env, &mut controller, &t.seeds, p.max_steps, |c, e| {
                c.reseed(stream(e));
            })
            .with_context(|| format!("{label}: planning on variant {}", t.id))?;
            task.inc();
            Ok(rows_of(cell.data, t, &cell.spec.name, cell.seed, &episodes))
        })
        .collect::<Result<_>>()?;
    task.finish();
    let rows: Vec<Row> = per_target.into_iter().flatten().collect();
    pipeline::write_rows(&path, &key, &rows)?;
    let elapsed = t0.elapsed();
    tracing::info!(
        label,
        seconds = elapsed.as_secs_f64(),
        variants = targets.len(),
        "planning done"
    );
    timings.add("plan", elapsed);
    Ok(rows)
}

/// The random policy's and the oracle's rows of a family (cached under
/// `out/plan/<family>/reference.csv`): random on every planned variant of every split, the
/// oracle on the first `oracle_variants_per_split` planned variants of each oracle split.
pub fn reference_rows(
    profile: &Profile,
    data: &FamilyData,
    out: &Path,
    timings: &mut super::Timings,
) -> Result<Vec<Row>> {
    let p = &profile.planning;
    if p.episodes == 0 {
        return Ok(Vec::new());
    }
    let targets = targets(profile, data, |s| data.set.count(s) > 0)?;
    let path = out.join("plan").join(&data.family).join("reference.csv");
    let key = sha256_hex(&format!(
        "{}{}{}",
        data.family,
        serde_json::to_string(p).expect("planning serializes"),
        targets_key(&targets)
    ));
    if let Some(rows) = pipeline::cached_rows(&path, &key)? {
        tracing::info!(family = data.family, "random and oracle planning reused");
        return Ok(rows);
    }
    let t0 = std::time::Instant::now();
    let seed = profile.seeds[0];
    let mut oracle_rank = std::collections::BTreeMap::<Split, usize>::new();
    let oracle: Vec<bool> = targets
        .iter()
        .map(|t| {
            let rank = oracle_rank.entry(t.split).or_default();
            *rank += 1;
            p.oracle_episodes > 0
                && p.oracle_splits.contains(&t.split)
                && (p.oracle_variants_per_split == 0 || *rank <= p.oracle_variants_per_split)
        })
        .collect();
    let family = &data.family;
    let task = variants_task(&format!("{family}/{RANDOM}+{ORACLE}"), targets.len());
    let per_target: Vec<Vec<Row>> = targets
        .par_iter()
        .zip(&oracle)
        .map(|(t, &with_oracle)| -> Result<Vec<Row>> {
            let mut env = t.env(data, p)?;
            let stream =
                |who: &str, e: usize| derive_seed(p.seed, &format!("{who}/{family}/{}/{e}", t.id));
            let mut random = UniformRandom::new(stream(RANDOM, 0));
            let episodes = play(&mut env, &mut random, &t.seeds, p.max_steps, |c, e| {
                *c = UniformRandom::new(stream(RANDOM, e));
            })
            .with_context(|| format!("{family}: random policy on variant {}", t.id))?;
            let mut rows = rows_of(data, t, RANDOM, seed, &episodes);
            if with_oracle {
                let mppi = Mppi::new(p.oracle_mppi(), stream(ORACLE, 0))?;
                let mut controller = OracleController::new(mppi, &env)?;
                let seeds = &t.seeds[..p.oracle_episodes];
                let episodes = play(&mut env, &mut controller, seeds, p.max_steps, |c, e| {
                    c.mppi.reseed(stream(ORACLE, e));
                })
                .with_context(|| format!("{family}: oracle on variant {}", t.id))?;
                rows.extend(rows_of(data, t, ORACLE, seed, &episodes));
            }
            task.inc();
            Ok(rows)
        })
        .collect::<Result<_>>()?;
    task.finish();
    let rows: Vec<Row> = per_target.into_iter().flatten().collect();
    pipeline::write_rows(&path, &key, &rows)?;
    let elapsed = t0.elapsed();
    tracing::info!(
        family,
        seconds = elapsed.as_secs_f64(),
        "random and oracle planning done"
    );
    timings.add("plan", elapsed);
    Ok(rows)
}

/// `return_normalized` rows: for every `return` row of a learned model on a variant that has
/// both a `random` and an `oracle` return, `(R − R_random) / (R_oracle − R_random)`; variants
/// where the oracle does not beat the random policy are left out (the ratio is undefined).
pub fn normalized_returns(rows: &[Row]) -> Vec<Row> {
    let reference = |model: &str, r: &Row| {
        rows.iter()
            .find(|o| {
                o.metric == RETURN
                    && o.model == model
                    && (o.family.as_str(), o.split.as_str(), o.variant.as_str())
                        == (r.family.as_str(), r.split.as_str(), r.variant.as_str())
            })
            .map(|o| o.value)
    };
    rows.iter()
        .filter(|r| r.metric == RETURN && r.model != RANDOM && r.model != ORACLE)
        .filter_map(|r| {
            let (random, oracle) = (reference(RANDOM, r)?, reference(ORACLE, r)?);
            let value = normalized_return(r.value, random, oracle).ok()?;
            Some(Row {
                metric: RETURN_NORMALIZED.into(),
                value,
                ..r.clone()
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use graphop_splits::{CollectionConfig, FamilyModel, SplitTable, generate};

    fn root() -> std::path::PathBuf {
        crate::test_root()
    }

    fn smoke() -> (Profile, SplitTable, SplitSet) {
        let r = root();
        let profile = Profile::load(&r.join("data/profiles/smoke.toml")).unwrap();
        let table = SplitTable::from_path(r.join("data/splits.toml")).unwrap();
        let set = generate(&table, "hopper", &profile.splits, profile.split_seed).unwrap();
        (profile, table, set)
    }

    fn row(model: &str, variant: &str, value: f64) -> Row {
        Row {
            family: "hopper".into(),
            split: "train".into(),
            variant: variant.into(),
            model: model.into(),
            seed: 0,
            metric: RETURN.into(),
            horizon: 0,
            value,
        }
    }

    #[test]
    fn normalization_needs_random_and_oracle_of_the_same_variant() {
        let rows = vec![
            row(RANDOM, "a", 10.0),
            row(ORACLE, "a", 30.0),
            row("graphop", "a", 25.0),
            row(RANDOM, "b", 10.0),
            row("graphop", "b", 25.0),
            row(RANDOM, "c", 10.0),
            row(ORACLE, "c", 5.0),
            row("graphop", "c", 7.0),
        ];
        let n = normalized_returns(&rows);
        assert_eq!(n.len(), 1, "{n:?}");
        assert_eq!((n[0].variant.as_str(), n[0].value), ("a", 0.75));
        assert_eq!(n[0].metric, RETURN_NORMALIZED);
    }

    #[test]
    fn planned_variants_are_evenly_spaced_and_episode_seeds_are_stable() {
        let (profile, _, set) = smoke();
        let all: Vec<&Variant> = set.split(Split::Extrapolation).collect();
        let some = planned_variants(&set, Split::Extrapolation, 2);
        assert_eq!(some.len(), 2);
        assert_eq!(some[0].id, all[0].id);
        assert_eq!(some[1].id, all[all.len() / 2].id);
        assert_eq!(
            planned_variants(&set, Split::Extrapolation, 0).len(),
            all.len()
        );
        assert!(
            all.len() > 2,
            "the smoke profile has {} extrapolation variants",
            all.len()
        );
        let mut p = profile.planning.clone();
        p.episodes = 3;
        let a = episode_seeds(&p, "hopper", &all[0].id);
        assert_eq!(a, episode_seeds(&p, "hopper", &all[0].id));
        assert_eq!(a.len(), 3);
        assert_ne!(a, episode_seeds(&p, "hopper", &all[1].id));
        assert_ne!(a[0], a[1]);
    }

    #[test]
    fn live_observations_match_the_layout_of_the_training_segments() {
        let (profile, table, set) = smoke();
        let fm = FamilyModel::load(&table, "hopper", root().join("data/models")).unwrap();
        let variant = set.split(Split::Train).next().unwrap();
        let prepared = PreparedVariant::new(&fm, variant).unwrap();
        let config = CollectionConfig::new(1, 3, 0, 0, 0);
        let task = graphop_sim::Task::Hopper;
        let d = graphop_splits::collect_variant(task, "hopper", &prepared, &config).unwrap();
        let seg = graphop_splits::segment(&task.spec(), &d.data, 0, 0, 1, 0);
        let batch = graphop_morph::SegmentBatch::from_segments(
            vec![d.data.statics.clone()],
            &[seg],
            1,
            d.data.obs_dim,
        )
        .unwrap();
        let expected = ObservationBatch::of_segments(&batch, 0).unwrap();
        // The planning environment reset to the dataset's initial state (the collection's
        // reset goes through the same restore) observes exactly what training read.
        let mut env =
            LocomotionEnv::new(task, prepared.model.clone(), env_config(&profile.planning))
                .unwrap();
        let obs = env
            .reset_to_state(&d.data.qpos[..d.data.nq], &d.data.qvel[..d.data.nv])
            .unwrap();
        let live = observation_batch(&obs).unwrap();
        assert_eq!(live, expected);
        assert_eq!(live.node_features.rows(), 4, "Hopper's four bodies");
    }
}
