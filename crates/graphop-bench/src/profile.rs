//! Benchmark profiles (`data/profiles/{smoke,quick,standard,paper}.toml`): what `bench-splits` runs.
//!
//! Unknown keys are rejected by serde; [`Profile::validate`] checks every range and names the
//! offending field.

use std::path::{Path, PathBuf};

use crate::error::{Result, ResultExt as _, bail, ensure, invalid};
use graphop_plan::{MppiConfig, PlanError};
use graphop_splits::{CollectionConfig, HORIZONS, Split, SplitSpec};
use graphop_wm::{Ablation, FeatureDims, LossWeights, RolloutEdgeFeatures, WmConfig};
use serde::{Deserialize, Serialize};

/// The families of the benchmark's own split table (`data/splits.toml`).
pub const FAMILIES: [&str; 3] = ["hopper", "walker2d", "half_cheetah"];

/// The split table a profile reads unless it names its own.
pub const DEFAULT_TABLE: &str = "data/splits.toml";

/// A benchmark profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Profile name; results go to `results/<name>/`.
    pub name: String,
    /// Seed of the split generation (the collection seed lives in `collection`).
    pub split_seed: u64,
    /// Families to run: entries of the split table (`hopper`, `walker2d`, `half_cheetah`,
    /// or one's own).
    pub families: Vec<String>,
    /// The split table whose families and quantities the profile runs, relative to the
    /// working directory; `None`: [`DEFAULT_TABLE`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table: Option<PathBuf>,
    /// Training seeds of every model.
    pub seeds: Vec<u64>,
    /// Split sizes (graphop-splits `SplitSpec`).
    pub splits: SplitSpec,
    /// At most this many variants of each test split are kept (evenly spaced in generation
    /// order); training splits are never subsampled. 0 keeps every variant.
    pub max_test_variants_per_split: usize,
    /// Dataset collection (graphop-splits `CollectionConfig`).
    pub collection: CollectionConfig,
    /// Training budget shared by every model.
    pub train: TrainSection,
    /// Models to train and evaluate; each entry is one model kind with its sizes.
    pub models: Vec<ModelSpec>,
    /// Evaluation settings.
    pub eval: EvalSection,
    /// Planning evaluation (zero-shot MPPI in the real simulator).
    pub planning: PlanningSection,
}

/// Training settings shared by every model and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSection {
    /// Optimizer steps.
    pub steps: u64,
    /// Segments per batch.
    pub batch_size: usize,
    /// Paired segments per batch (0 disables the paired loss).
    pub paired_batch_size: usize,
    /// Training horizon H_train.
    pub horizon: usize,
    /// Adam learning rate.
    pub lr: f32,
    /// Checkpoint every this many steps.
    pub checkpoint_every: u64,
}

/// Evaluation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSection {
    /// Prediction horizons (a subset of 1, 5, 10, 25).
    pub horizons: Vec<usize>,
    /// Segments of each variant's dataset the open-loop rollouts start in (its first ones).
    pub segments_per_variant: usize,
    /// Rollout starts per segment, evenly spaced over the steps a rollout of the longest
    /// horizon fits in (`graphop_bench::evaluate::starts`); 1 starts at step 0 only.
    #[serde(default = "one")]
    pub starts_per_segment: usize,
}

fn one() -> usize {
    1
}

/// The episode cap of the planning evaluation: gymnasium v5's time limit of the three tasks.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// Planning evaluation (paper Sec. "Model-Based Control with Variable Graphs"): every trained
/// model plans zero-shot with MPPI on morphologies of every split it is evaluated on, in the
/// real simulator with health termination on; a uniform-random policy plays the same
/// episodes, and the oracle (MPPI through the true simulator, same budget) plays the first
/// `oracle_episodes` of them on a few variants, so returns can be normalized between the two.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanningSection {
    /// Episodes per planned variant, for every model × seed and the random policy; 0 turns
    /// the planning evaluation off.
    pub episodes: usize,
    /// At most this many variants of each split are planned on (evenly spaced in split-set
    /// order, after `max_test_variants_per_split`); 0 plans on every variant.
    pub variants_per_split: usize,
    /// Episode length cap in environment steps (at most gymnasium's 1000).
    pub max_steps: usize,
    /// Seed of the episode resets, the random policy and the oracle planner.
    pub seed: u64,
    /// Oracle episodes per oracle variant (the first of the `episodes` resets); 0: no oracle.
    pub oracle_episodes: usize,
    /// At most this many of each oracle split's planned variants get oracle episodes (the
    /// first ones); 0: all of them.
    pub oracle_variants_per_split: usize,
    /// The splits with oracle episodes.
    pub oracle_splits: Vec<Split>,
    /// The MPPI planner of the learned models (graphop-plan `MppiConfig`). The oracle uses
    /// the same budget with `policy_samples = 0` (the simulator has no policy prior: every
    /// candidate is Gaussian).
    pub mppi: MppiConfig,
}

impl PlanningSection {
    /// The oracle's planner: the same budget without policy-prior candidates.
    pub fn oracle_mppi(&self) -> MppiConfig {
        MppiConfig {
            policy_samples: 0,
            ..self.mppi.clone()
        }
    }
}

/// The kinds of world model the runner can build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// GraphOp-WM (graphop-wm `GraphOpWm`).
    Graphop,
    /// The interaction-network graph baseline with static attributes as inputs
    /// (graphop-wm `GnnWm`).
    Gnn,
    /// The flat TD-MPC2-style MLP world model.
    Mlp,
    /// The MLP with the flat static-attribute vector as context.
    MlpContext,
}

impl ModelKind {
    /// Whether the model takes a graph of another size than it was trained on (the
    /// `topology` split): the graph models do; the MLPs' input and output widths are the
    /// training family's observation, action and context widths.
    pub fn takes_new_topology(self) -> bool {
        matches!(self, ModelKind::Graphop | ModelKind::Gnn)
    }
}

/// One model of the profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Name used in results (`graphop`, `mlp-context`, `graphop-no-low-rank`, …).
    pub name: String,
    /// The model kind.
    pub kind: ModelKind,
    /// Latent width.
    pub latent_dim: usize,
    /// Hidden width.
    pub hidden_dim: usize,
    /// Width of the morphology encoder and small heads (graph kinds only).
    #[serde(default)]
    pub morph_dim: Option<usize>,
    /// Rank r of the nonlocal modes (graph kinds only).
    #[serde(default)]
    pub rank: Option<usize>,
    /// SimNorm group size.
    pub simnorm_group: usize,
    /// Std of the truncated-normal initializer.
    pub init_std: f32,
    /// Ablation switches (graphop only).
    #[serde(default)]
    pub ablation: Ablation,
    /// The edge joint state of latent rollouts (graphop only): `decoded` when absent, the
    /// better of the two in the `ablate` profile (Hopper extrapolation at H = 10: 0.202
    /// against 0.244 frozen; HalfCheetah within the seed spread).
    #[serde(default)]
    pub rollout_edge_features: Option<RolloutEdgeFeatures>,
    /// Weights of Eq. (total_loss) that differ from the defaults, by the field names of
    /// [`LossWeights`] (e.g. `loss = { value = 0.0, q = 0.0, policy = 0.0 }`: no TD learning);
    /// absent, the defaults. Left out of the content key when absent, so every other run
    /// keeps its key.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loss: Option<toml::Table>,
}

impl ModelSpec {
    /// The rollout edge features this spec trains with: the profile's choice, else
    /// `Decoded` for GraphOp-WM (the benchmark's default) and `Frozen` for the other kinds,
    /// which have no basis to feed.
    pub fn rollout_edge_features(&self) -> RolloutEdgeFeatures {
        match (self.rollout_edge_features, self.kind) {
            (Some(choice), _) => choice,
            (None, ModelKind::Graphop) => RolloutEdgeFeatures::Decoded,
            (None, _) => RolloutEdgeFeatures::Frozen,
        }
    }

    /// The loss weights this spec trains with: [`LossWeights::default`] with the spec's
    /// `loss` entries over it, range-checked; an unknown or mistyped entry is an error
    /// naming it.
    pub fn loss_weights(&self) -> Result<LossWeights> {
        let base = LossWeights::default();
        let Some(over) = &self.loss else {
            return Ok(base);
        };
        let field = format!("model `{}`: field `loss`", self.name);
        let mut table = toml::Table::try_from(&base)
            .map_err(|e| invalid!("{field}: the defaults do not serialize: {e}"))?;
        table.extend(over.iter().map(|(k, v)| (k.clone(), v.clone())));
        let weights: LossWeights = table.try_into().map_err(|e| invalid!("{field}: {e}"))?;
        weights.validate().context(field)?;
        Ok(weights)
    }

    /// The graph world model configuration of this spec (graphop and gnn kinds) for graphs
    /// with `body_types` body types of a family of `task` (whose root fixes the observation's
    /// root columns): the spec's sizes and ablation over `WmConfig::reference`, validated.
    pub fn wm_config(&self, body_types: usize, task: graphop_sim::Task) -> Result<WmConfig> {
        let (root_qpos, root_qvel) = task.spec().root.observed_root();
        let small = self.morph_dim.unwrap_or(self.hidden_dim);
        let base = WmConfig::reference();
        let cfg = WmConfig {
            latent_dim: self.latent_dim,
            hidden_dim: self.hidden_dim,
            morph_dim: small,
            small_hidden_dim: small,
            rank: self.rank.unwrap_or(base.rank),
            simnorm_group: self.simnorm_group,
            init_std: self.init_std,
            dims: FeatureDims {
                root_qpos,
                root_qvel,
                ..FeatureDims::morph_schema(body_types)
            },
            ablation: self.ablation.clone(),
            rollout_edge_features: self.rollout_edge_features(),
            loss: self.loss_weights()?,
            ..base
        };
        cfg.validate()
            .with_context(|| format!("model `{}`", self.name))?;
        Ok(cfg)
    }
}

/// Where a profile name or path points: `smoke` → `data/profiles/smoke.toml`.
pub fn resolve(name_or_path: &str) -> PathBuf {
    let p = Path::new(name_or_path);
    if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
        p.to_path_buf()
    } else {
        Path::new("data/profiles").join(format!("{name_or_path}.toml"))
    }
}

impl Profile {
    /// Reads and validates a profile file.
    pub fn load(path: &Path) -> Result<Profile> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read profile {}", path.display()))?;
        Profile::parse(&text, &path.display().to_string())
    }

    /// Parses and validates a profile; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Profile> {
        let profile: Profile =
            toml::from_str(text).with_context(|| format!("{origin}: invalid profile"))?;
        profile
            .validate()
            .with_context(|| format!("{origin}: invalid profile"))?;
        Ok(profile)
    }

    /// The profile's split table, with every family of the profile defined in it.
    pub fn split_table(&self) -> Result<graphop_splits::SplitTable> {
        let path = self
            .table
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_TABLE));
        let table = graphop_splits::SplitTable::from_path(&path)?;
        for (i, f) in self.families.iter().enumerate() {
            if table.family(f).is_err() {
                let known: Vec<&str> = table.family_names().collect();
                bail!(
                    "field `families[{i}]`: unknown family {f:?} (the split table {} defines {known:?})",
                    path.display()
                );
            }
        }
        Ok(table)
    }

    /// Range checks of every field (errors name the field; the families are checked
    /// against the split table by [`Profile::split_table`]).
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            bail!(
                "field `name`: must be non-empty ASCII letters, digits, `-` or `_`, got {:?}",
                self.name
            );
        }
        if self.families.is_empty() {
            bail!("field `families`: must list at least one family");
        }
        for (i, f) in self.families.iter().enumerate() {
            // Family names become directory names.
            if f.is_empty()
                || !f
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                bail!(
                    "field `families[{i}]`: must be non-empty ASCII letters, digits, `-` or `_`, got {f:?}"
                );
            }
            if self.families[..i].contains(f) {
                bail!("field `families[{i}]`: {f:?} listed twice");
            }
        }
        if self.seeds.is_empty() {
            bail!("field `seeds`: must list at least one seed");
        }
        for (i, s) in self.seeds.iter().enumerate() {
            if self.seeds[..i].contains(s) {
                bail!("field `seeds[{i}]`: seed {s} listed twice");
            }
        }
        self.collection
            .validate()
            .map_err(|e| invalid!("field `collection`: {e}"))?;
        self.validate_sizes()?;
        self.validate_training()
    }

    /// Upper bounds on every count and size, checked before anything is allocated, so that a
    /// typo such as `batch_size = 1e12` is a clear error instead of an abort or a run without
    /// end. The bounds are far above any profile that fits a cluster node.
    fn validate_sizes(&self) -> Result<()> {
        let t = &self.train;
        let checks = [
            self.split_limits(),
            self.collection_limits(),
            self.run_limits(),
            self.model_limits(),
        ]
        .concat();
        for (field, value, max) in checks {
            ensure!(
                value <= max,
                "field `{field}`: {value} exceeds the limit {max}"
            );
        }
        // The trainer splits every batch into equal data-parallel shards.
        let shards = graphop_wm::trainer::DEFAULT_SHARDS;
        for (field, n) in [
            ("train.batch_size", t.batch_size),
            ("train.paired_batch_size", t.paired_batch_size),
        ] {
            ensure!(
                n.is_multiple_of(shards),
                "field `{field}`: {n} is not a multiple of {shards} (the trainer's data-parallel shards)"
            );
        }
        Ok(())
    }

    /// `(field, value, limit)` of the split sizes.
    fn split_limits(&self) -> Vec<(String, u64, u64)> {
        let s = &self.splits;
        vec![
            ("splits.train".into(), s.train as u64, 4096),
            (
                "splits.interpolation_combinations".into(),
                s.interpolation_combinations as u64,
                4096,
            ),
            (
                "splits.extrapolation_per_side".into(),
                s.extrapolation_per_side as u64,
                256,
            ),
            (
                "splits.extrapolation_multi_factor".into(),
                s.extrapolation_multi_factor as u64,
                4096,
            ),
            ("splits.corner_train".into(), s.corner_train as u64, 4096),
            ("splits.corner_test".into(), s.corner_test as u64, 4096),
            ("splits.lhs_restarts".into(), s.lhs_restarts as u64, 1000),
            (
                "splits.lhs_iterations_per_point".into(),
                s.lhs_iterations_per_point as u64,
                100_000,
            ),
        ]
    }

    /// `(field, value, limit)` of the collection sizes, and of the states per variant.
    fn collection_limits(&self) -> Vec<(String, u64, u64)> {
        let c = &self.collection;
        vec![
            (
                "collection.segments_per_variant".into(),
                c.segments_per_variant as u64,
                100_000,
            ),
            (
                "collection.segment_length".into(),
                c.segment_length as u64,
                100_000,
            ),
            (
                "collection.paired_pairs".into(),
                c.paired_pairs.unwrap_or(0) as u64,
                100_000,
            ),
            (
                "collection.paired_segments_per_pair".into(),
                c.paired_segments_per_pair as u64,
                100_000,
            ),
            (
                "collection.paired_segment_length".into(),
                c.paired_segment_length as u64,
                100_000,
            ),
            (
                "collection: segments_per_variant × (segment_length + 1) states".into(),
                c.segments_per_variant
                    .saturating_mul(c.segment_length.saturating_add(1)) as u64,
                4_000_000,
            ),
        ]
    }

    /// `(field, value, limit)` of the training and planning sizes.
    fn run_limits(&self) -> Vec<(String, u64, u64)> {
        let (t, p) = (&self.train, &self.planning);
        vec![
            ("train.steps".into(), t.steps, 100_000_000),
            ("train.batch_size".into(), t.batch_size as u64, 65_536),
            (
                "train.paired_batch_size".into(),
                t.paired_batch_size as u64,
                65_536,
            ),
            ("planning.episodes".into(), p.episodes as u64, 10_000),
            (
                "planning.max_steps".into(),
                p.max_steps as u64,
                MAX_EPISODE_STEPS as u64,
            ),
            (
                "planning.mppi.samples".into(),
                p.mppi.samples as u64,
                65_536,
            ),
            (
                "planning.mppi.iterations".into(),
                p.mppi.iterations as u64,
                1000,
            ),
            ("planning.mppi.horizon".into(), p.mppi.horizon as u64, 1000),
        ]
    }

    /// `(field, value, limit)` of every model's sizes.
    fn model_limits(&self) -> Vec<(String, u64, u64)> {
        let mut checks = Vec::new();
        for (i, m) in self.models.iter().enumerate() {
            checks.push((format!("models[{i}].latent_dim"), m.latent_dim as u64, 4096));
            checks.push((
                format!("models[{i}].hidden_dim"),
                m.hidden_dim as u64,
                16_384,
            ));
            checks.push((
                format!("models[{i}].morph_dim"),
                m.morph_dim.unwrap_or(1) as u64,
                4096,
            ));
            checks.push((format!("models[{i}].rank"), m.rank.unwrap_or(1) as u64, 64));
        }
        checks
    }

    fn validate_training(&self) -> Result<()> {
        let t = &self.train;
        if t.steps == 0 {
            bail!("field `train.steps`: must be at least 1");
        }
        if t.batch_size == 0 {
            bail!("field `train.batch_size`: must be at least 1");
        }
        if t.horizon == 0 || t.horizon > self.collection.segment_length {
            bail!(
                "field `train.horizon`: must lie in 1..={} (the collection's segment_length), got {}",
                self.collection.segment_length,
                t.horizon
            );
        }
        if !(t.lr > 0.0 && t.lr.is_finite() && t.lr < 1.0) {
            bail!("field `train.lr`: must lie in (0, 1), got {}", t.lr);
        }
        if t.checkpoint_every == 0 {
            bail!("field `train.checkpoint_every`: must be at least 1");
        }
        if self.models.is_empty() {
            bail!("field `models`: must list at least one model");
        }
        for (i, m) in self.models.iter().enumerate() {
            if self.models[..i].iter().any(|o| o.name == m.name) {
                bail!("field `models[{i}].name`: model {:?} listed twice", m.name);
            }
            validate_model(i, m)?;
        }
        self.validate_eval()?;
        self.validate_planning()
    }

    fn validate_eval(&self) -> Result<()> {
        let e = &self.eval;
        if e.horizons.is_empty() {
            bail!("field `eval.horizons`: must list at least one horizon");
        }
        for (i, h) in e.horizons.iter().enumerate() {
            if !HORIZONS.contains(h) {
                bail!(
                    "field `eval.horizons[{i}]`: {h} is not one of the benchmark horizons {HORIZONS:?}"
                );
            }
            if e.horizons[..i].iter().any(|p| p >= h) {
                bail!("field `eval.horizons[{i}]`: horizons must be strictly increasing");
            }
            if *h > self.collection.segment_length {
                bail!(
                    "field `eval.horizons[{i}]`: {h} exceeds the collection's segment_length {}",
                    self.collection.segment_length
                );
            }
        }
        if e.segments_per_variant == 0
            || e.segments_per_variant > self.collection.segments_per_variant
        {
            bail!(
                "field `eval.segments_per_variant`: must lie in 1..={} (the collection's segments_per_variant), got {}",
                self.collection.segments_per_variant,
                e.segments_per_variant
            );
        }
        let room = self
            .collection
            .segment_length
            .saturating_sub(self.max_horizon());
        if e.starts_per_segment == 0
            || (e.starts_per_segment > 1 && e.starts_per_segment > room + 1)
        {
            bail!(
                "field `eval.starts_per_segment`: must lie in 1..={} (segment_length − the longest horizon + 1), got {}",
                room + 1,
                e.starts_per_segment
            );
        }
        Ok(())
    }

    /// The open-loop rollout starts of a variant's dataset under this profile.
    pub fn eval_starts(
        &self,
        dataset: &graphop_splits::VariantDataset,
    ) -> Result<Vec<crate::evaluate::Start>> {
        crate::evaluate::starts(
            &dataset.data,
            self.eval.segments_per_variant,
            self.eval.starts_per_segment,
            self.max_horizon(),
        )
        .with_context(|| format!("evaluation starts of variant {}", dataset.info().id))
    }

    fn validate_planning(&self) -> Result<()> {
        let p = &self.planning;
        p.mppi.validate().map_err(|e| match e {
            PlanError::InvalidConfig { field, reason } => {
                invalid!("field `planning.mppi.{field}`: {reason}")
            }
            other => invalid!("field `planning.mppi`: {other}"),
        })?;
        if p.max_steps == 0 || p.max_steps > MAX_EPISODE_STEPS {
            bail!(
                "field `planning.max_steps`: must lie in 1..={MAX_EPISODE_STEPS} (gymnasium's time limit), got {}",
                p.max_steps
            );
        }
        if p.oracle_episodes > p.episodes {
            bail!(
                "field `planning.oracle_episodes`: must not exceed planning.episodes ({}): the oracle replays the first resets of the models' episodes, got {}",
                p.episodes,
                p.oracle_episodes
            );
        }
        if p.oracle_episodes > 0 && p.oracle_splits.is_empty() {
            bail!(
                "field `planning.oracle_splits`: must list at least one split when oracle_episodes > 0"
            );
        }
        for (i, s) in p.oracle_splits.iter().enumerate() {
            if p.oracle_splits[..i].contains(s) {
                bail!("field `planning.oracle_splits[{i}]`: split `{s}` listed twice");
            }
        }
        Ok(())
    }

    /// The largest evaluation horizon.
    pub fn max_horizon(&self) -> usize {
        *self
            .eval
            .horizons
            .last()
            .expect("validated: at least one horizon")
    }
}

/// The checks of one `[[models]]` entry (`models[i]`): name, sizes, and the fields that
/// apply to its kind only.
fn validate_model(i: usize, m: &ModelSpec) -> Result<()> {
    let field = |f: &str| format!("models[{i}].{f}");
    if m.name.is_empty()
        || !m
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        bail!(
            "field `{}`: must be non-empty ASCII letters, digits, `-` or `_`",
            field("name")
        );
    }
    for (f, v) in [
        ("latent_dim", m.latent_dim),
        ("hidden_dim", m.hidden_dim),
        ("simnorm_group", m.simnorm_group),
    ] {
        if v == 0 {
            bail!("field `{}`: must be at least 1", field(f));
        }
    }
    if !m.latent_dim.is_multiple_of(m.simnorm_group) {
        bail!(
            "field `{}`: {} does not divide latent_dim {}",
            field("simnorm_group"),
            m.simnorm_group,
            m.latent_dim
        );
    }
    if !(m.init_std > 0.0 && m.init_std.is_finite()) {
        bail!(
            "field `{}`: must be positive, got {}",
            field("init_std"),
            m.init_std
        );
    }
    let graph_only = m.morph_dim.is_some() || m.rank.is_some() || m.ablation != Ablation::default();
    match m.kind {
        ModelKind::Gnn if m.ablation != Ablation::default() => {
            bail!(
                "field `{}`: ablation applies to kind `graphop` only",
                field("ablation")
            );
        }
        ModelKind::Gnn | ModelKind::Mlp | ModelKind::MlpContext
            if m.rollout_edge_features.is_some() =>
        {
            bail!(
                "field `{}`: applies to kind `graphop` only",
                field("rollout_edge_features")
            );
        }
        ModelKind::Graphop | ModelKind::Gnn => {
            if m.morph_dim == Some(0) {
                bail!("field `{}`: must be at least 1", field("morph_dim"));
            }
            if m.rank == Some(0) {
                bail!("field `{}`: must be at least 1", field("rank"));
            }
        }
        ModelKind::Mlp | ModelKind::MlpContext if graph_only => {
            bail!(
                "field `{}`: morph_dim, rank and ablation apply to the graph kinds only",
                field("kind")
            );
        }
        ModelKind::Mlp | ModelKind::MlpContext => {}
    }
    m.loss_weights().map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> String {
        let path = crate::test_root().join(format!("data/profiles/{name}.toml"));
        std::fs::read_to_string(path).unwrap()
    }

    /// Every profile under `data/profiles/` parses, validates and is named as its file.
    #[test]
    fn shipped_profiles_parse_and_validate() {
        let dir = crate::test_root().join("data/profiles");
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert!(names.len() >= 9, "{names:?}");
        for name in &names {
            let p = Profile::parse(&shipped(name), name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(&p.name, name);
        }
    }

    #[test]
    fn graphop_rolls_out_with_decoded_edges_unless_the_profile_says_frozen() {
        let p = Profile::parse(&shipped("smoke"), "smoke").unwrap();
        let spec = |name: &str| p.models.iter().find(|m| m.name == name).unwrap();
        let features = |name: &str| {
            spec(name)
                .wm_config(3, graphop_sim::Task::Hopper)
                .unwrap()
                .rollout_edge_features
        };
        assert_eq!(spec("graphop").rollout_edge_features, None);
        assert_eq!(features("graphop"), RolloutEdgeFeatures::Decoded);
        assert_eq!(features("graphop-frozen"), RolloutEdgeFeatures::Frozen);
        assert_eq!(features("gnn"), RolloutEdgeFeatures::Frozen);
    }

    #[test]
    fn unknown_key_is_rejected() {
        let text = shipped("smoke").replace("split_seed", "split_seed_typo");
        let err = Profile::parse(&text, "smoke").unwrap_err().chain();
        assert!(err.contains("split_seed_typo"), "{err}");
    }

    /// A model's `loss` table sets the named weights over the defaults, for the graph and the
    /// MLP kinds; a misspelt, mistyped or negative weight is refused naming it; a spec without
    /// the table serializes (and so keys its runs) as before the field existed.
    #[test]
    fn loss_overrides_set_named_weights_and_bad_ones_are_refused() {
        let with_loss = |model: &str, table: &str| {
            shipped("smoke").replacen(
                &format!("name = \"{model}\"\n"),
                &format!("name = \"{model}\"\nloss = {table}\n"),
                1,
            )
        };
        for model in ["graphop", "mlp"] {
            let text = with_loss(model, "{ value = 0.0, q = 0.0, policy = 0.0 }");
            let p = Profile::parse(&text, "smoke").unwrap();
            let spec = p.models.iter().find(|m| m.name == model).unwrap();
            let w = spec.loss_weights().unwrap();
            let d = LossWeights::default();
            assert_eq!((w.value, w.q, w.policy), (0.0, 0.0, 0.0), "{model}");
            assert_eq!(
                (w.reward, w.dynamics, w.gamma),
                (d.reward, d.dynamics, d.gamma)
            );
        }
        let graph = Profile::parse(&with_loss("graphop", "{ value = 0.0 }"), "smoke").unwrap();
        let spec = graph.models.iter().find(|m| m.name == "graphop").unwrap();
        let cfg = spec.wm_config(3, graphop_sim::Task::Hopper).unwrap();
        assert_eq!(
            cfg.loss.value, 0.0,
            "the graph models train with the override"
        );
        for (table, named) in [
            ("{ valu = 0.0 }", "valu"),
            ("{ value = \"none\" }", "value"),
            ("{ value = -1.0 }", "loss.value"),
            ("{ gamma = 2.0 }", "loss.gamma"),
        ] {
            let err = Profile::parse(&with_loss("graphop", table), "smoke")
                .unwrap_err()
                .chain();
            assert!(
                err.contains(named) && err.contains("`loss`"),
                "{table}: {err}"
            );
        }
        let plain = Profile::parse(&shipped("smoke"), "smoke").unwrap();
        let json = serde_json::to_string(&plain.models[0]).unwrap();
        assert!(!json.contains("\"loss\""), "{json}");
    }

    #[test]
    fn out_of_range_fields_are_named() {
        let base = Profile::parse(&shipped("smoke"), "smoke").unwrap();
        let mut p = base.clone();
        p.eval.horizons = vec![1, 7];
        assert!(
            p.validate()
                .unwrap_err()
                .chain()
                .contains("eval.horizons[1]")
        );
        let mut p = base.clone();
        p.families.push("../octopus".into());
        assert!(p.validate().unwrap_err().chain().contains("families[1]"));
        let mut p = base.clone();
        p.families.push("octopus".into());
        p.table = Some(crate::test_root().join(DEFAULT_TABLE));
        assert!(
            p.validate().is_ok(),
            "the table decides which families exist"
        );
        let err = p.split_table().unwrap_err().chain();
        assert!(
            err.contains("families[1]") && err.contains("\"octopus\""),
            "{err}"
        );
        let mut p = base.clone();
        p.train.horizon = p.collection.segment_length + 1;
        assert!(p.validate().unwrap_err().chain().contains("train.horizon"));
        let mut p = base.clone();
        p.models[0].simnorm_group = 3;
        assert!(
            p.validate()
                .unwrap_err()
                .chain()
                .contains("models[0].simnorm_group")
        );
        let mut p = base.clone();
        p.seeds = vec![1, 1];
        assert!(p.validate().unwrap_err().chain().contains("seeds[1]"));
    }

    #[test]
    fn regression_huge_sizes_are_refused_before_any_allocation() {
        let base = Profile::parse(&shipped("smoke"), "smoke").unwrap();
        type Edit = fn(&mut Profile);
        let cases: [(&str, Edit); 7] = [
            ("train.batch_size", |p| {
                p.train.batch_size = 1_000_000_000_000
            }),
            ("models[0].latent_dim", |p| {
                p.models[0].latent_dim = 100_000_000
            }),
            ("models[0].hidden_dim", |p| {
                p.models[0].hidden_dim = 1_000_000
            }),
            ("planning.mppi.samples", |p| {
                p.planning.mppi.samples = 1_000_000_000_000
            }),
            ("splits.lhs_iterations_per_point", |p| {
                p.splits.lhs_iterations_per_point = 1_000_000_000_000
            }),
            ("train.steps", |p| p.train.steps = u64::MAX),
            ("train.batch_size", |p| p.train.batch_size = 33),
        ];
        for (field, edit) in cases {
            let mut p = base.clone();
            edit(&mut p);
            let err = p.validate().unwrap_err().chain();
            assert!(err.contains(&format!("field `{field}`")), "{field}: {err}");
        }
    }

    #[test]
    fn planning_fields_are_checked_and_named() {
        let base = Profile::parse(&shipped("quick"), "quick").unwrap();
        let text = shipped("quick").replace("oracle_splits =", "oracle_split =");
        let err = Profile::parse(&text, "quick").unwrap_err().chain();
        assert!(err.contains("oracle_split"), "{err}");
        let text =
            shipped("quick").replace("temperature = 0.5", "temperature = 0.5\nmomentum = 0.1");
        let err = Profile::parse(&text, "quick").unwrap_err().chain();
        assert!(err.contains("momentum"), "{err}");
        type Edit = fn(&mut PlanningSection);
        let cases: [(&str, Edit); 5] = [
            ("planning.mppi.elites", |p| {
                p.mppi.elites = p.mppi.samples + 1
            }),
            ("planning.mppi.policy_samples", |p| {
                p.mppi.policy_samples = p.mppi.samples
            }),
            ("planning.max_steps", |p| {
                p.max_steps = MAX_EPISODE_STEPS + 1
            }),
            ("planning.oracle_episodes", |p| {
                p.oracle_episodes = p.episodes + 1
            }),
            ("planning.oracle_splits[1]", |p| {
                p.oracle_splits = vec![Split::Train, Split::Train]
            }),
        ];
        for (field, edit) in cases {
            let mut p = base.clone();
            edit(&mut p.planning);
            let err = p.validate().unwrap_err().chain();
            assert!(err.contains(&format!("`{field}`")), "{field}: {err}");
        }
        assert_eq!(base.planning.oracle_mppi().policy_samples, 0);
        assert_eq!(
            base.planning.oracle_mppi().samples,
            base.planning.mppi.samples
        );
    }

    #[test]
    fn names_resolve_to_profile_files() {
        assert_eq!(resolve("smoke"), Path::new("data/profiles/smoke.toml"));
        assert_eq!(resolve("tests/x.toml"), Path::new("tests/x.toml"));
    }
}
