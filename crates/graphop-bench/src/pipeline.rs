//! The stages of `bench-splits` for one family: splits → MJCF variants → datasets (cached by
//! content hash) → train-only normalizers → training of every model × seed (checkpointed,
//! resumed) → evaluation of every model on every split (open-loop prediction here, planning
//! returns in [`super::planning`]).

use std::path::{Path, PathBuf};

use crate::error::{BenchError, Result, ResultExt as _, bail, ensure};
use graphop_sim::Task;
use graphop_splits::{
    DatasetNormalizers, DatasetSource, Datasets, FamilyModel, Manifest, Split, SplitSet,
    SplitTable, VariantDataset, generate, sha256_hex, write_atomic,
};
use graphop_wm::baselines::{GnnWm, MlpWm, MlpWmConfig};
use graphop_wm::trainer::{TrainConfig, Trainable, Trainer};
use graphop_wm::{GraphOpWm, WorldModel};

use super::csv::Row;
use super::curve::{self, Curve};
use super::evaluate;
use super::headline::{FORWARD_VELOCITY, HEALTHY_SHARE};
use super::profile::{ModelKind, ModelSpec, Profile};
use super::progress::{Counts, Work};

/// Name of the "predict no change" reference in the results.
pub const NO_CHANGE: &str = "no-change";

/// The prepared data of one family.
pub struct FamilyData {
    /// Family name.
    pub family: String,
    /// The task of the family.
    pub task: Task,
    /// The split set, its test splits reduced to the profile's stratified choice.
    pub set: SplitSet,
    /// Which variants were kept, and the stratum each stands for.
    pub selection: Vec<graphop_splits::Chosen>,
    /// The split table the set was generated from.
    pub table: SplitTable,
    /// The manifest with MJCF hashes.
    pub manifest: Manifest,
    /// Datasets of every variant and training pair.
    pub datasets: Datasets,
    /// Normalizers per training split present.
    pub normalizers: Vec<DatasetNormalizers>,
    /// The canonical model and its edits (compiles the variants the planner plays on).
    pub family_model: FamilyModel,
    /// Per variant with appended links (the `topology` split), by id: the canonical joint
    /// each of its joints is or copies ([`FamilyModel::joint_sources`]), which maps its
    /// observation columns onto the training split's for scoring.
    pub joint_sources: Vec<(String, Vec<usize>)>,
}

impl FamilyData {
    /// The variant of the split set with id `id`.
    pub fn variant(&self, id: &str) -> Result<&graphop_splits::Variant> {
        self.set
            .variants
            .iter()
            .find(|v| v.id == id)
            .with_context(|| format!("variant {id} is not in the split set of {}", self.family))
    }
}

/// The training splits a split set needs (train, and corner_train when present).
pub fn training_splits(set: &SplitSet) -> Vec<Split> {
    Split::ALL
        .into_iter()
        .filter(|s| s.is_training() && set.count(*s) > 0)
        .collect()
}

/// Splits, MJCF variants (written to `out/mjcf/<family>/`), datasets (cached under
/// `out/data/<family>/`) and normalizers of one family, its canonical model read from its
/// table entry's `model` or `data/models/`.
pub fn prepare_family(
    profile: &Profile,
    table: &SplitTable,
    family: &str,
    out: &Path,
    timings: &mut super::Timings,
) -> Result<FamilyData> {
    let fm = FamilyModel::load(table, family, "data/models")?;
    prepare_family_model(profile, table, fm, out, timings)
}

/// [`prepare_family`] of the family of `fm`, a canonical model already loaded (the Python
/// package's embedded copy).
pub fn prepare_family_model(
    profile: &Profile,
    table: &SplitTable,
    fm: FamilyModel,
    out: &Path,
    timings: &mut super::Timings,
) -> Result<FamilyData> {
    let t0 = std::time::Instant::now();
    let family = fm.family();
    let task: Task = fm.task();
    let mut set = generate(table, family, &profile.splits, profile.split_seed)
        .with_context(|| format!("generating the splits of {family}"))?;
    let selection =
        graphop_splits::stratified(table, &mut set, profile.max_test_variants_per_split);
    let mjcf_dir = out.join("mjcf").join(family);
    let manifest = fm
        .write_variants(&set, &mjcf_dir)
        .with_context(|| format!("writing the MJCF variants of {family}"))?;
    timings.add("splits+mjcf", t0.elapsed());
    tracing::info!(
        family,
        variants = set.variants.len(),
        "split set generated, MJCF written"
    );

    let t0 = std::time::Instant::now();
    let data_dir = out.join("data").join(family);
    std::fs::create_dir_all(&data_dir)?;
    let datasets = collect(profile, family, &fm, &set, &data_dir)?;
    timings.add("data", t0.elapsed());

    let t0 = std::time::Instant::now();
    let mut normalizers = Vec::new();
    for split in training_splits(&set) {
        let n = DatasetNormalizers::fit(datasets.variants.iter(), split)
            .with_context(|| format!("fitting the {split} normalizers of {family}"))?;
        n.save(&data_dir)?;
        normalizers.push(n);
    }
    timings.add("normalizers", t0.elapsed());
    let joint_sources = set
        .variants
        .iter()
        .filter(|v| v.morphology.extra_links() > 0)
        .map(|v| Ok((v.id.clone(), fm.joint_sources(&v.morphology)?)))
        .collect::<Result<_>>()?;
    Ok(FamilyData {
        family: family.to_string(),
        task,
        set,
        selection,
        table: table.clone(),
        manifest,
        datasets,
        normalizers,
        family_model: fm,
        joint_sources,
    })
}

/// The datasets of every split of the family (stage `data`, one unit per file), with a line
/// saying which were collected now and which were found in the cache.
fn collect(
    profile: &Profile,
    family: &str,
    fm: &FamilyModel,
    set: &SplitSet,
    data_dir: &Path,
) -> Result<Datasets> {
    let task = std::sync::Mutex::new(None::<Work>);
    let datasets = Datasets::ensure_reporting(
        data_dir,
        fm,
        set,
        &Split::ALL,
        &profile.collection,
        |done, total| {
            task.lock()
                .expect("progress lock")
                .get_or_insert_with(|| {
                    Work::start("data", family, "files", Counts::Own, total as u64, 0)
                })
                .set(done as u64);
        },
    )
    .with_context(|| format!("collecting the datasets of {family}"))?;
    if let Some(task) = task.into_inner().expect("progress lock") {
        task.finish();
    }
    for (path, reason) in &datasets.regenerated {
        tracing::warn!(path = %path.display(), reason, "dataset regenerated");
    }
    let (reused, made) = (
        datasets.reused,
        datasets.collected + datasets.regenerated.len(),
    );
    let steps = datasets.simulated_steps;
    match (reused, made) {
        (0, _) => tracing::info!(
            family,
            files = made,
            simulated_steps = steps,
            "datasets collected"
        ),
        (_, 0) => tracing::info!(
            family,
            files = reused,
            "datasets reused (found in the cache)"
        ),
        _ => tracing::info!(
            family,
            collected = made,
            simulated_steps = steps,
            found_in_cache = reused,
            "datasets collected, the rest reused"
        ),
    }
    Ok(datasets)
}

/// Shapes a model needs from the family's graphs.
pub(crate) struct FamilyShapes {
    task: Task,
    body_types: usize,
    obs_dim: usize,
    action_dim: usize,
    context_dim: usize,
}

pub(crate) fn shapes(data: &FamilyData) -> Result<FamilyShapes> {
    let d = data.datasets.variants.first().context("no datasets")?;
    let statics = &d.data.statics;
    Ok(FamilyShapes {
        task: data.task,
        body_types: statics.topology().num_types(),
        obs_dim: d.data.obs_dim,
        action_dim: d.data.action_dim,
        context_dim: statics.node_attrs().len() + statics.edge_attrs().len(),
    })
}

/// A model of the profile, built for a family.
pub(crate) enum Built {
    Graphop(Box<GraphOpWm>),
    Gnn(Box<GnnWm>),
    Mlp(Box<MlpWm>),
}

impl Built {
    /// The model through the `WorldModel` interface.
    pub(crate) fn world_model(&mut self) -> &mut dyn WorldModel {
        match self {
            Built::Graphop(m) => m.as_mut(),
            Built::Gnn(m) => m.as_mut(),
            Built::Mlp(m) => m.as_mut(),
        }
    }

    /// An independent copy with equal parameters (the MLP baselines are not `Clone`: a fresh
    /// model of the same spec gets a copy of the parameter store).
    pub(crate) fn replica(&self, spec: &ModelSpec, shapes: &FamilyShapes) -> Result<Built> {
        Ok(match self {
            Built::Graphop(m) => Built::Graphop(m.clone()),
            Built::Gnn(m) => Built::Gnn(m.clone()),
            Built::Mlp(m) => mlp_replica(spec, shapes, m)?,
        })
    }
}

/// A fresh MLP baseline of `spec` holding a copy of `m`'s parameters.
fn mlp_replica(spec: &ModelSpec, shapes: &FamilyShapes, m: &MlpWm) -> Result<Built> {
    let Built::Mlp(mut copy) = build(spec, shapes, 0)? else {
        bail!("model `{}`: the spec is not an MLP kind", spec.name);
    };
    *Trainable::params_mut(copy.as_mut()) = Trainable::params(m).clone();
    Ok(Built::Mlp(copy))
}

fn build(spec: &ModelSpec, s: &FamilyShapes, seed: u64) -> Result<Built> {
    let field = |e: graphop_wm::WmError| BenchError::Context {
        context: format!("model `{}`", spec.name),
        source: Box::new(e.into()),
    };
    Ok(match spec.kind {
        ModelKind::Graphop | ModelKind::Gnn => {
            let cfg = spec.wm_config(s.body_types, s.task)?;
            if spec.kind == ModelKind::Gnn {
                Built::Gnn(Box::new(GnnWm::new(cfg, seed).map_err(field)?))
            } else {
                Built::Graphop(Box::new(GraphOpWm::new(cfg, seed).map_err(field)?))
            }
        }
        ModelKind::Mlp | ModelKind::MlpContext => {
            let context = if spec.kind == ModelKind::MlpContext {
                s.context_dim
            } else {
                0
            };
            let (root_qpos, root_qvel) = s.task.spec().root.observed_root();
            let cfg = MlpWmConfig {
                latent_dim: spec.latent_dim,
                hidden_dim: spec.hidden_dim,
                simnorm_group: spec.simnorm_group,
                init_std: spec.init_std,
                loss: spec.loss_weights()?,
                ..MlpWmConfig::for_family(s.obs_dim, s.action_dim, context)
            }
            .with_root(root_qpos, root_qvel);
            Built::Mlp(Box::new(MlpWm::new(cfg, seed).map_err(field)?))
        }
    })
}

/// Mixes a seed with a stream label (SplitMix64 finalizer over FNV-1a of the label).
pub fn derive_seed(seed: u64, label: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in label.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let mut z = seed ^ h;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One training run: a model, a seed and a training split of a family.
pub struct Cell<'a> {
    /// The family's data.
    pub data: &'a FamilyData,
    /// The training split.
    pub training: Split,
    /// The model.
    pub spec: &'a ModelSpec,
    /// The seed.
    pub seed: u64,
}

/// Version of what a cached run, evaluation or planning row means: bump it whenever the
/// models, their training objective, the evaluation rule or the planner change in a way the
/// content keys (profile, model spec, training configuration, dataset hashes) cannot see, so
/// that no stale result is reused. Part of every cell's content key.
pub const SEMANTICS_VERSION: u32 = 7;

/// The run directory of (family, training split, model, seed): `out/runs/<Cell::label>`.
pub fn run_dir(out: &Path, family: &str, training: Split, model: &str, seed: u64) -> PathBuf {
    out.join("runs")
        .join(family)
        .join(training.to_string())
        .join(model)
        .join(format!("seed-{seed}"))
}

impl Cell<'_> {
    /// `family/training split/model/seed-S`: names the run directory and the cached rows.
    pub fn label(&self) -> String {
        format!(
            "{}/{}/{}/seed-{}",
            self.data.family, self.training, self.spec.name, self.seed
        )
    }

    fn run_dir(&self, out: &Path) -> PathBuf {
        run_dir(
            out,
            &self.data.family,
            self.training,
            &self.spec.name,
            self.seed,
        )
    }

    /// Content key of the run: the semantics version, model spec, the whole training
    /// configuration (profile budget and the trainer's defaults), family and the cache keys of
    /// the training datasets. A run directory with another key is stale and restarted.
    pub(crate) fn key(&self, profile: &Profile) -> String {
        let mut text = format!("semantics={SEMANTICS_VERSION}\n");
        text.push_str(&serde_json::to_string(self.spec).expect("spec serializes"));
        // The resolved choice, so that a changed default is a changed key.
        let features = self.spec.rollout_edge_features();
        text.push_str(&format!("\nrollout_edge_features={features:?}\n"));
        text.push_str(&serde_json::to_string(&profile.train).expect("train serializes"));
        text.push_str(
            &serde_json::to_string(&train_config(profile, self)).expect("config serializes"),
        );
        text.push_str(&self.label());
        for d in self.data.datasets.split(self.training) {
            text.push_str(&d.meta.cache_key);
        }
        for p in &self.data.datasets.pairs {
            text.push_str(&p.meta.cache_key);
        }
        sha256_hex(&text)
    }
}

fn train_config(profile: &Profile, cell: &Cell<'_>) -> TrainConfig {
    let t = &profile.train;
    TrainConfig {
        steps: t.steps,
        batch_size: t.batch_size,
        paired_batch_size: t.paired_batch_size,
        horizon: t.horizon,
        lr: t.lr,
        checkpoint_every: t.checkpoint_every,
        seed: derive_seed(cell.seed, &format!("train/{}", cell.label())),
        ..TrainConfig::default()
    }
}

/// Why a stage wants a cell's trained model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Want {
    /// The training stage: a finished checkpoint found there is work of an earlier run.
    Training,
    /// A later stage (planning) loads the model the training stage left.
    Loading,
}

/// What a training run needs besides its model: where it lives, what it is called, what its
/// learning curve is scored on, and which stage asks for it.
struct Run<'a, 'c> {
    profile: &'a Profile,
    cell: &'a Cell<'c>,
    dir: &'a Path,
    label: &'a str,
    want: Want,
}

fn train_model<M: Trainable>(
    model: M,
    cfg: TrainConfig,
    run: &Run<'_, '_>,
    source: &mut DatasetSource,
    replica: impl Fn(&M) -> Result<Built>,
) -> Result<M> {
    let label = run.label;
    let (every, steps) = (cfg.checkpoint_every, cfg.steps);
    let mut trainer = tracing::info_span!("cell", label)
        .in_scope(|| Trainer::new(model, cfg, run.dir))
        .with_context(|| format!("{label}: cannot start or resume training"))?;
    let start = trainer.step_count();
    let mut curve = Curve::load(run.dir, start)?;
    let point = |curve: &mut Curve, trainer: &Trainer<M>, step: u64| -> Result<()> {
        let mut copy = replica(trainer.model())?;
        curve.record(run.profile, run.cell, step, copy.world_model())
    };
    if start > 0 && curve::is_point(start, every, steps) && !curve.has(start) {
        point(&mut curve, &trainer, start)?;
    }
    if trainer.finished() {
        match run.want {
            Want::Training => {
                super::progress::found_done(start);
                tracing::info!(
                    label,
                    steps = start,
                    "training reused (finished checkpoint)"
                );
            }
            Want::Loading => tracing::debug!(label, steps = start, "trained model loaded"),
        }
        return Ok(trainer.into_model());
    }
    let t0 = std::time::Instant::now();
    let task = Work::start("train", label, "steps", Counts::RunSteps, steps, start);
    while !trainer.finished() {
        let r = trainer
            .step(source)
            .with_context(|| format!("{label}: training failed"))?;
        task.set(r.step);
        if curve::is_point(r.step, every, steps) {
            point(&mut curve, &trainer, r.step)?;
        }
    }
    task.finish();
    let seconds = (t0.elapsed().as_secs_f64() * 10.0).round() / 10.0;
    let trained = steps - start;
    if start == 0 {
        tracing::info!(label, steps = trained, seconds, "trained");
    } else {
        tracing::info!(
            label,
            steps = trained,
            seconds,
            resumed_from = start,
            "trained"
        );
    }
    if trainer.skipped_total() > 0 {
        tracing::warn!(
            label,
            skipped = trainer.skipped_total(),
            "non-finite steps were skipped"
        );
    }
    Ok(trainer.into_model())
}

/// Trains (or resumes, or reuses) the cell's model, then evaluates it on every split whose
/// training split is the cell's; evaluation rows are cached under `out/eval/` by content key.
pub fn run_cell(
    profile: &Profile,
    cell: &Cell<'_>,
    out: &Path,
    timings: &mut super::Timings,
) -> Result<Vec<Row>> {
    let label = cell.label();
    let key = cell.key(profile);
    let eval_path = out.join("eval").join(format!("{label}.csv"));
    let eval_key = sha256_hex(&format!(
        "{key}{}{}",
        serde_json::to_string(&profile.eval).expect("eval serializes"),
        eval_splits(cell)
            .iter()
            .map(|d| d.meta.cache_key.as_str())
            .collect::<String>()
    ));
    if let Some(rows) = cached_rows(&eval_path, &eval_key)? {
        tracing::info!(label, "evaluation reused");
        return Ok(rows);
    }
    let mut built = trained_model(profile, cell, out, Want::Training, timings)?;
    let t0 = std::time::Instant::now();
    let mut rows = evaluate_cell(profile, cell, built.world_model())?;
    rows.extend(Curve::load(&cell.run_dir(out), u64::MAX)?.into_rows());
    rows.extend(training_log_rows(cell, out)?);
    write_rows(&eval_path, &eval_key, &rows)?;
    timings.add("eval", t0.elapsed());
    Ok(rows)
}

/// The operator-diagnostic and loss-share rows of the cell's training log.
fn training_log_rows(cell: &Cell<'_>, out: &Path) -> Result<Vec<Row>> {
    let weights = cell.spec.loss_weights()?;
    let split = cell.training.to_string();
    let id = crate::training_log::RunId {
        family: &cell.data.family,
        split: &split,
        model: &cell.spec.name,
        seed: cell.seed,
    };
    crate::training_log::rows(&cell.run_dir(out), &id, &weights)
}

/// The cell's trained model: training resumed from the run directory's last checkpoint, or
/// the finished checkpoint reused (a run directory with another content key is restarted).
/// `want` says which stage asks, and so what the log says of a finished checkpoint.
pub(crate) fn trained_model(
    profile: &Profile,
    cell: &Cell<'_>,
    out: &Path,
    want: Want,
    timings: &mut super::Timings,
) -> Result<Built> {
    let label = cell.label();
    let dir = cell.run_dir(out);
    let key = cell.key(profile);
    let key_path = dir.join("key.txt");
    match std::fs::read_to_string(&key_path) {
        Ok(k) if k.trim() == key => {}
        Ok(_) => {
            tracing::warn!(
                label,
                "run directory has another content key: restarting it"
            );
            std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
        }
        Err(_) if dir.exists() => {
            std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
        }
        Err(_) => {}
    }
    std::fs::create_dir_all(&dir)?;
    write_atomic(&key_path, format!("{key}\n").as_bytes())?;

    let t0 = std::time::Instant::now();
    let shapes = shapes(cell.data)?;
    let init_seed = derive_seed(cell.seed, &format!("init/{label}"));
    let mut source = DatasetSource::new(&cell.data.datasets, cell.training, cell.data.task)?;
    let cfg = train_config(profile, cell);
    let run = Run {
        profile,
        cell,
        dir: &dir,
        label: &label,
        want,
    };
    let spec = cell.spec;
    let built = match build(spec, &shapes, init_seed)? {
        Built::Graphop(m) => {
            Built::Graphop(Box::new(train_model(*m, cfg, &run, &mut source, |m| {
                Ok(Built::Graphop(Box::new(m.clone())))
            })?))
        }
        Built::Gnn(m) => Built::Gnn(Box::new(train_model(*m, cfg, &run, &mut source, |m| {
            Ok(Built::Gnn(Box::new(m.clone())))
        })?)),
        Built::Mlp(m) => Built::Mlp(Box::new(train_model(*m, cfg, &run, &mut source, |m| {
            mlp_replica(spec, &shapes, m)
        })?)),
    };
    timings.add("train", t0.elapsed());
    Ok(built)
}

/// The datasets a cell is evaluated on: every variant whose split trains on the cell's split,
/// but for a model that cannot take a new topology ([`ModelKind::takes_new_topology`]) the
/// variants with appended links (the report says "n/a" for them).
pub(crate) fn eval_splits<'a>(cell: &Cell<'a>) -> Vec<&'a VariantDataset> {
    let topology = cell.spec.kind.takes_new_topology();
    cell.data
        .datasets
        .variants
        .iter()
        .filter(|d| d.info().split.training_split() == cell.training)
        .filter(|d| topology || d.info().extra_links == 0)
        .collect()
}

fn normalizer(data: &FamilyData, training: Split) -> Result<&DatasetNormalizers> {
    data.normalizers
        .iter()
        .find(|n| n.split == training)
        .with_context(|| format!("no {training} normalizers for {}", data.family))
}

fn evaluate_cell(
    profile: &Profile,
    cell: &Cell<'_>,
    model: &mut dyn WorldModel,
) -> Result<Vec<Row>> {
    let datasets = eval_splits(cell);
    let task = Work::start(
        "eval",
        &cell.label(),
        "variants",
        Counts::Own,
        datasets.len() as u64,
        0,
    );
    let mut rows = Vec::new();
    for d in datasets {
        let scoring = Scoring::of(profile, d)?;
        let predicted = scoring
            .predict(model, cell.data.task)
            .with_context(|| format!("{}: predicting variant {}", cell.label(), d.info().id))?;
        rows.extend(scoring.rows(
            cell.data,
            &cell.spec.name,
            cell.seed,
            &predicted,
            &profile.eval.horizons,
        )?);
        task.inc();
    }
    task.finish();
    Ok(rows)
}

/// What one variant's rows are scored on: its dataset, the rollout starts and their length.
pub(crate) struct Scoring<'a> {
    /// The variant's dataset.
    pub(crate) dataset: &'a VariantDataset,
    /// Where the rollouts start.
    pub(crate) starts: Vec<evaluate::Start>,
    /// Steps per rollout.
    pub(crate) horizon: usize,
}

impl<'a> Scoring<'a> {
    /// The profile's evaluation of `dataset`: its starts, rolled to the longest horizon.
    pub(crate) fn of(profile: &Profile, dataset: &'a VariantDataset) -> Result<Scoring<'a>> {
        Ok(Scoring {
            dataset,
            starts: profile.eval_starts(dataset)?,
            horizon: profile.max_horizon(),
        })
    }

    /// A world model's predicted rollouts ([`evaluate::predict`]).
    pub(crate) fn predict(
        &self,
        model: &mut dyn WorldModel,
        task: graphop_sim::Task,
    ) -> Result<Vec<f64>> {
        evaluate::predict(model, task, self.dataset, &self.starts, self.horizon)
    }

    /// The `nmse` rows of `model` (seed `seed`) at `horizons`: `predicted` scored against the
    /// recorded rollouts with the training-split std.
    pub(crate) fn rows(
        &self,
        data: &FamilyData,
        model: &str,
        seed: u64,
        predicted: &[f64],
        horizons: &[usize],
    ) -> Result<Vec<Row>> {
        let (d, std) = (self.dataset, scoring_std(data, self.dataset)?);
        Ok(
            evaluate::score(predicted, d, &self.starts, self.horizon, &std, horizons)?
                .into_iter()
                .map(|e| Row {
                    family: data.family.clone(),
                    split: d.info().split.to_string(),
                    variant: d.info().id.clone(),
                    model: model.to_string(),
                    seed,
                    metric: "nmse".into(),
                    horizon: e.horizon,
                    value: e.nmse,
                })
                .collect(),
        )
    }
}

/// The training-split std that scores a variant's errors (each observation dimension); a
/// topology variant's come from [`topology_scales`].
pub(crate) fn scoring_std(data: &FamilyData, d: &VariantDataset) -> Result<Vec<f64>> {
    let scales = normalizer(data, d.info().split.training_split())?
        .observation
        .scales();
    if d.info().extra_links == 0 {
        return Ok(scales);
    }
    topology_scales(data, d, &scales)
}

/// The scoring std of a variant with appended links, whose observation has more joint
/// columns than the training split's: its root columns keep the training std, and the `q`
/// and `q̇` columns of each joint take those of the training joint it is or, on an appended
/// link, copies ([`FamilyData::joint_sources`]).
fn topology_scales(data: &FamilyData, d: &VariantDataset, scales: &[f64]) -> Result<Vec<f64>> {
    let id = &d.info().id;
    let (_, sources) = data
        .joint_sources
        .iter()
        .find(|(v, _)| v == id)
        .with_context(|| format!("variant {id} has no joint map of its appended links"))?;
    let (rp, rv) = data.task.spec().root.observed_root();
    let trained = scales.len().saturating_sub(rp + rv) / 2;
    ensure!(
        scales.len() == rp + rv + 2 * trained && d.data.obs_dim == rp + rv + 2 * sources.len(),
        "variant {id}: {} observation columns for {} joints, the training split {} for {trained}",
        d.data.obs_dim,
        sources.len(),
        scales.len()
    );
    ensure!(
        sources.iter().all(|&s| s < trained),
        "variant {id}: a joint maps outside the training split's {trained} joints"
    );
    let joint = |offset: usize| sources.iter().map(move |&s| scales[offset + s]);
    Ok(scales[..rp]
        .iter()
        .copied()
        .chain(joint(rp))
        .chain(scales[rp + trained..rp + trained + rv].iter().copied())
        .chain(joint(rp + trained + rv))
        .collect())
}

/// What each variant's dataset shows: the share of healthy states and the mean forward
/// (root x) velocity over every recorded state (model `-`, horizon 0).
pub fn dataset_rows(profile: &Profile, data: &FamilyData) -> Vec<Row> {
    let mut rows = Vec::new();
    for d in &data.datasets.variants {
        let a = &d.data;
        let healthy =
            a.healthy.iter().filter(|h| **h).count() as f64 / a.healthy.len().max(1) as f64;
        let states = a.qvel.len() / a.nv.max(1);
        let forward =
            a.qvel.chunks_exact(a.nv.max(1)).map(|v| v[0]).sum::<f64>() / states.max(1) as f64;
        for (metric, value) in [(HEALTHY_SHARE, healthy), (FORWARD_VELOCITY, forward)] {
            rows.push(Row {
                family: data.family.clone(),
                split: d.info().split.to_string(),
                variant: d.info().id.clone(),
                model: super::csv::NO_MODEL.to_string(),
                seed: profile.seeds[0],
                metric: metric.to_string(),
                horizon: 0,
                value,
            });
        }
    }
    rows
}

/// Rows of the "predict no change" reference on every split (one seed: the first).
pub fn no_change_rows(profile: &Profile, data: &FamilyData) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for d in &data.datasets.variants {
        let scoring = Scoring::of(profile, d)?;
        let predicted = evaluate::no_change(d, &scoring.starts, scoring.horizon);
        rows.extend(scoring.rows(
            data,
            NO_CHANGE,
            profile.seeds[0],
            &predicted,
            &profile.eval.horizons,
        )?);
    }
    Ok(rows)
}

/// The rows cached at `path` under content key `key`, or `None` when the file is absent,
/// carries another key or does not parse.
pub(crate) fn cached_rows(path: &Path, key: &str) -> Result<Option<Vec<Row>>> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(None);
    };
    let rest = match super::csv::unseal(&text, "key", key) {
        Ok(body) => body,
        Err(super::csv::Unsealed::OtherKey) => return Ok(None),
        Err(super::csv::Unsealed::Corrupted) => {
            tracing::warn!(path = %path.display(), "cache does not match its checksum: recomputing");
            return Ok(None);
        }
    };
    match super::csv::parse(rest, &path.display().to_string()) {
        Ok(rows) => Ok(Some(rows)),
        Err(e) => {
            tracing::warn!(path = %path.display(), error = %e, "unreadable evaluation cache: recomputing");
            Ok(None)
        }
    }
}

/// Writes `rows` to `path` atomically, headed by `# key=<key>`.
pub(crate) fn write_rows(path: &Path, key: &str, rows: &[Row]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let text = super::csv::seal("key", key, rows);
    write_atomic(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Fails when a training split has no data (nothing to train on).
pub fn check_training(data: &FamilyData) -> Result<()> {
    if data.datasets.split(Split::Train).next().is_none() {
        bail!("{}: no training datasets", data.family);
    }
    Ok(())
}
