//! Training over any [`SegmentSource`] (Algorithm 1): Adam, global-norm clipping, soft
//! target updates, atomic checkpoints with bit-identical resume, and non-finite-loss
//! handling.
//!
//! Every random choice of step `k` (the batch drawn from the source, the paired batch, the
//! policy noise) is a pure function of `(seed, k)`, so the RNG state of a run is its step
//! counter: a run killed at any point and restarted from its last checkpoint replays the same
//! steps and ends with bit-identical parameters.
//!
//! Checkpoint layout in the run directory: `ckpt-<step>/{params,adam}.safetensors` (the
//! directory is written under a temporary name and renamed), `latest` (the name of the newest
//! checkpoint, replaced atomically), and `losses.csv` (one row per step).

use crate::data_parallel::{DataParallel, ShardedLoss};
use crate::error::{Result, WmError};
use crate::loss::{
    LossOptions, LossOutput, LossTerms, OperatorDiagnostics, TrainingBatch, TrainingPairs,
    total_loss,
};
use crate::model::GraphOpWm;
use graphop_morph::{SegmentBatch, SegmentSource};
use graphop_tensor::{Adam, AdamConfig, Gradients, ParamId, ParamStore, Tape};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A model the [`Trainer`] can train: GraphOp-WM and every baseline. `Sync`: the shards of
/// a batch ([`TrainConfig::shards`]) read one model from several threads.
pub trait Trainable: Sync {
    /// The parameter store.
    fn params(&self) -> &ParamStore;
    /// The parameter store, mutable.
    fn params_mut(&mut self) -> &mut ParamStore;
    /// The parameters the optimizer updates (everything but target networks).
    fn trained_params(&self) -> Vec<ParamId>;
    /// Soft update of the target networks.
    fn update_target(&mut self, tau: f32) -> Result<()>;
    /// Whether the model uses paired batches (Eq. pair_loss); models without an operator
    /// to pair (the baselines) keep the default `false`.
    fn uses_pairs(&self) -> bool {
        false
    }
    /// Records the full training objective on a gradient tape.
    fn loss(
        &self,
        tape: &mut Tape<'_>,
        batch: &TrainingBatch,
        pairs: Option<&TrainingPairs>,
        opts: &LossOptions,
    ) -> Result<LossOutput>;
    /// The model's configuration as JSON (stored in checkpoints).
    fn config_json(&self) -> String;
    /// Fits the model's feature statistics ([`Normalization`](crate::Normalization)) on training batches;
    /// the trainer calls it once before the first step of a fresh run.
    fn fit_normalization(&mut self, batches: &[SegmentBatch]) -> Result<()>;
}

impl Trainable for GraphOpWm {
    fn params(&self) -> &ParamStore {
        GraphOpWm::params(self)
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        GraphOpWm::params_mut(self)
    }
    fn trained_params(&self) -> Vec<ParamId> {
        GraphOpWm::trained_params(self)
    }
    fn update_target(&mut self, tau: f32) -> Result<()> {
        GraphOpWm::update_target(self, tau)
    }
    fn uses_pairs(&self) -> bool {
        self.config().pair_weight() > 0.0
    }
    fn loss(
        &self,
        tape: &mut Tape<'_>,
        batch: &TrainingBatch,
        pairs: Option<&TrainingPairs>,
        opts: &LossOptions,
    ) -> Result<LossOutput> {
        total_loss(self, tape, batch, pairs, opts)
    }
    fn config_json(&self) -> String {
        serde_json::to_string(self.config()).expect("config serializes")
    }
    fn fit_normalization(&mut self, batches: &[SegmentBatch]) -> Result<()> {
        let n = self.normalization.clone();
        n.fit(self.params_mut(), batches)
    }
}

/// Settings of a training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Number of optimizer steps.
    pub steps: u64,
    /// Segments per batch (reference workload: 256).
    pub batch_size: usize,
    /// Paired segments per batch (64; 0 disables the paired loss).
    pub paired_batch_size: usize,
    /// H_train (3).
    pub horizon: usize,
    /// Adam learning rate (3e-4).
    pub lr: f32,
    /// Global gradient-norm clip (20).
    pub grad_clip: f32,
    /// Polyak rate of V̄ (0.01).
    pub tau: f32,
    /// EMA rate of the policy-loss Q scale (0.01).
    pub q_scale_tau: f32,
    /// Checkpoint every this many steps (and at the end).
    pub checkpoint_every: u64,
    /// Abort after this many non-finite losses in a row.
    pub max_nonfinite_in_row: u32,
    /// Seed of every random choice of the run.
    pub seed: u64,
    /// Batches drawn from the source to fit the model's feature statistics before the
    /// first step of a fresh run (0 keeps the model's statistics, e.g. when continuing to
    /// train a model whose statistics are already fitted).
    #[serde(default = "default_normalization_batches")]
    pub normalization_batches: usize,
    /// Data-parallel shards `S` of each batch: the batch split into `S` equal shards of
    /// consecutive segments (and the paired batch into `S` equal shards of pairs), each
    /// shard's objective recorded and differentiated on its own tape, in parallel on rayon's
    /// pool, and the gradients summed in shard order. Every term of the objective is a mean
    /// over segments (or pairs), so with equal shards `L = (1/S) Σ_s L_s` and
    /// `∇L = (1/S) Σ_s ∇L_s`: the step is the full-batch step up to floating-point rounding.
    /// The policy noise of a shard is its segments' rows of the full batch's draw. Results
    /// depend on `S`, never on the number of threads.
    #[serde(default = "default_shards")]
    pub shards: usize,
}

fn default_normalization_batches() -> usize {
    16
}

/// The default of [`TrainConfig::shards`]: one shard per core of the reference machine.
pub const DEFAULT_SHARDS: usize = 2;

fn default_shards() -> usize {
    DEFAULT_SHARDS
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 10_000,
            batch_size: 256,
            paired_batch_size: 64,
            horizon: 3,
            lr: 3e-4,
            grad_clip: 20.0,
            tau: 0.01,
            q_scale_tau: 0.01,
            checkpoint_every: 1000,
            max_nonfinite_in_row: 10,
            seed: 0,
            normalization_batches: default_normalization_batches(),
            shards: default_shards(),
        }
    }
}

impl TrainConfig {
    /// Range checks.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| WmError::Config {
            field: format!("train.{field}"),
            reason,
        };
        if self.batch_size == 0 {
            return Err(bad("batch_size", "must be at least 1".into()));
        }
        if self.horizon == 0 {
            return Err(bad("horizon", "must be at least 1".into()));
        }
        if self.checkpoint_every == 0 {
            return Err(bad("checkpoint_every", "must be at least 1".into()));
        }
        if self.max_nonfinite_in_row == 0 {
            return Err(bad("max_nonfinite_in_row", "must be at least 1".into()));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(bad("lr", format!("must be positive, got {}", self.lr)));
        }
        if self.grad_clip.is_nan() || self.grad_clip <= 0.0 {
            return Err(bad(
                "grad_clip",
                format!("must be positive, got {}", self.grad_clip),
            ));
        }
        if self.shards == 0 {
            return Err(bad("shards", "must be at least 1".into()));
        }
        for (field, n) in [
            ("batch_size", self.batch_size),
            ("paired_batch_size", self.paired_batch_size),
        ] {
            if !n.is_multiple_of(self.shards) {
                return Err(bad(
                    "shards",
                    format!(
                        "{} shards do not split {field} = {n} into equal parts",
                        self.shards
                    ),
                ));
            }
        }
        for (f, v) in [("tau", self.tau), ("q_scale_tau", self.q_scale_tau)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(f, format!("must lie in [0, 1], got {v}")));
            }
        }
        Ok(())
    }
}

/// What one call of [`Trainer::step`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport {
    /// The step number just completed (1-based).
    pub step: u64,
    /// Loss terms of the step.
    pub terms: LossTerms,
    /// Gradient norm before clipping (NaN when skipped).
    pub grad_norm: f32,
    /// Whether the update was skipped for a non-finite loss or gradient.
    pub skipped: bool,
}

/// Counters that a checkpoint carries besides parameters and optimizer moments.
#[derive(Clone, Copy, Debug, PartialEq)]
struct RunState {
    step: u64,
    q_scale: f32,
    nonfinite_in_row: u32,
    skipped_total: u64,
}

/// Mixes the run seed with a step and a stream id (SplitMix64 finalizer).
pub fn step_seed(seed: u64, step: u64, stream: u64) -> u64 {
    let mut z = seed
        ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn io_err(path: &Path, e: std::io::Error) -> WmError {
    WmError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

/// The trainer of any [`Trainable`] model.
pub struct Trainer<M: Trainable = GraphOpWm> {
    cfg: TrainConfig,
    model: M,
    opt: Adam,
    grads: Gradients,
    shards: DataParallel,
    state: RunState,
    dir: PathBuf,
}

impl<M: Trainable> Trainer<M> {
    /// A trainer for `model` writing to `dir`; resumes from `dir`'s latest checkpoint if there
    /// is one (the model must then have the same parameter names and shapes).
    pub fn new(model: M, cfg: TrainConfig, dir: &Path) -> Result<Self> {
        cfg.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let opt = Adam::new(
            AdamConfig::adam(cfg.lr),
            model.params(),
            model.trained_params(),
        )?;
        let grads = Gradients::new(model.params());
        let shards = DataParallel::new(model.params(), cfg.shards)?;
        let mut t = Self {
            cfg,
            model,
            opt,
            grads,
            shards,
            state: RunState {
                step: 0,
                q_scale: 1.0,
                nonfinite_in_row: 0,
                skipped_total: 0,
            },
            dir: dir.to_path_buf(),
        };
        t.resume()?;
        Ok(t)
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// Consumes the trainer, returning the model.
    pub fn into_model(self) -> M {
        self.model
    }

    /// Steps completed.
    pub fn step_count(&self) -> u64 {
        self.state.step
    }

    /// Whether the configured number of steps is done.
    pub fn finished(&self) -> bool {
        self.state.step >= self.cfg.steps
    }

    /// Number of skipped (non-finite) steps so far.
    pub fn skipped_total(&self) -> u64 {
        self.state.skipped_total
    }

    /// Fits the model's feature statistics on `normalization_batches` batches of the source
    /// (their seeds are a function of the run seed, so a restarted run refits the same).
    fn fit_normalization<S: SegmentSource>(&mut self, source: &mut S) -> Result<()> {
        let src = |e: S::Error| WmError::Source(Box::new(e));
        let batches = (0..self.cfg.normalization_batches as u64)
            .map(|j| {
                source
                    .next_batch(
                        step_seed(self.cfg.seed, j, 4),
                        self.cfg.batch_size,
                        self.cfg.horizon,
                    )
                    .map_err(src)
            })
            .collect::<Result<Vec<_>>>()?;
        self.model.fit_normalization(&batches)
    }

    /// One optimizer step on a batch drawn from `source` (the first step of a fresh run
    /// fits the feature statistics first).
    pub fn step<S: SegmentSource>(&mut self, source: &mut S) -> Result<StepReport> {
        let k = self.state.step;
        if k == 0 && self.cfg.normalization_batches > 0 {
            self.fit_normalization(source)?;
        }
        let seed = self.cfg.seed;
        let src = |e: S::Error| WmError::Source(Box::new(e));
        let seg = source
            .next_batch(step_seed(seed, k, 1), self.cfg.batch_size, self.cfg.horizon)
            .map_err(src)?;
        let batch = TrainingBatch::from_segments(&seg)?;
        let pairs = if self.cfg.paired_batch_size > 0 && self.model.uses_pairs() {
            source
                .next_paired_batch(step_seed(seed, k, 2), self.cfg.paired_batch_size)
                .map_err(src)?
                .map(|p| -> Result<TrainingPairs> {
                    Ok(TrainingPairs {
                        first: TrainingBatch::from_segments(&p.first)?,
                        second: TrainingBatch::from_segments(&p.second)?,
                    })
                })
                .transpose()?
        } else {
            None
        };
        let opts = LossOptions {
            q_scale: self.state.q_scale,
            noise_seed: step_seed(seed, k, 3),
            first_segment: 0,
        };
        let ShardedLoss {
            terms,
            policy_q_t0: q0,
        } = self.shards.loss_and_gradients(
            &self.model,
            &batch,
            pairs.as_ref(),
            &opts,
            &mut self.grads,
        )?;
        let ids = self.opt.params().to_vec();
        let norm = if terms.total.is_finite() {
            self.grads.clip_global_norm(&ids, self.cfg.grad_clip)
        } else {
            f32::NAN
        };
        let skipped = !norm.is_finite();
        self.state.step += 1;
        if skipped {
            self.state.nonfinite_in_row += 1;
            self.state.skipped_total += 1;
            tracing::warn!(
                step = self.state.step,
                total = terms.total,
                in_row = self.state.nonfinite_in_row,
                "non-finite loss or gradient: update skipped"
            );
            if self.state.nonfinite_in_row >= self.cfg.max_nonfinite_in_row {
                return Err(WmError::Diverged {
                    step: self.state.step,
                    in_row: self.state.nonfinite_in_row,
                });
            }
        } else {
            self.state.nonfinite_in_row = 0;
            self.opt.step(self.model.params_mut(), &self.grads)?;
            self.model.update_target(self.cfg.tau)?;
            self.update_q_scale(&q0);
        }
        let report = StepReport {
            step: self.state.step,
            terms,
            grad_norm: norm,
            skipped,
        };
        self.log(&report)?;
        if self.state.step.is_multiple_of(self.cfg.checkpoint_every) || self.finished() {
            self.save_checkpoint()?;
        }
        Ok(report)
    }

    /// Runs until the configured number of steps, calling `on_step` after each.
    pub fn run<S: SegmentSource>(
        &mut self,
        source: &mut S,
        mut on_step: impl FnMut(&StepReport),
    ) -> Result<()> {
        while !self.finished() {
            let r = self.step(source)?;
            on_step(&r);
        }
        Ok(())
    }

    /// TD-MPC2's running Q scale: EMA towards the 5–95 % percentile range (at least 1).
    fn update_q_scale(&mut self, q: &[f32]) {
        let mut v: Vec<f32> = q.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return;
        }
        v.sort_by(f32::total_cmp);
        let at = |p: f32| v[((v.len() - 1) as f32 * p).round() as usize];
        let range = (at(0.95) - at(0.05)).max(1.0);
        self.state.q_scale += self.cfg.q_scale_tau * (range - self.state.q_scale);
    }

    fn log(&self, r: &StepReport) -> Result<()> {
        let path = self.dir.join("losses.csv");
        let new = !path.exists();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| io_err(&path, e))?;
        if new {
            writeln!(
                f,
                "step,total,dynamics,observation,decode,reward,value,q,pair,op,policy,grad_norm,\
                 skipped,one_plus_d_mean,one_plus_d_std,step_ratio,gain,gate_d,gate_w,gate_s"
            )
            .map_err(|e| io_err(&path, e))?;
        }
        let t = &r.terms;
        // The operator columns stay empty for models without a structured operator.
        let o = &t.operator;
        let operator = if *o == OperatorDiagnostics::default() {
            ",,,,,,".to_string()
        } else {
            format!(
                "{},{},{},{},{},{},{}",
                o.one_plus_d_mean,
                o.one_plus_d_std,
                o.step_ratio,
                o.gain,
                o.gate_d,
                o.gate_w,
                o.gate_s
            )
        };
        writeln!(
            f,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{operator}",
            r.step,
            t.total,
            t.dynamics,
            t.observation,
            t.decode,
            t.reward,
            t.value,
            t.q,
            t.pair,
            t.op,
            t.policy,
            r.grad_norm,
            r.skipped as u8
        )
        .map_err(|e| io_err(&path, e))
    }

    /// Writes `ckpt-<step>` atomically and points `latest` at it; older checkpoints are
    /// removed.
    pub fn save_checkpoint(&self) -> Result<()> {
        let name = format!("ckpt-{:09}", self.state.step);
        let tmp = self.dir.join(format!("{name}.tmp"));
        let fin = self.dir.join(&name);
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
        let mut meta = BTreeMap::new();
        meta.insert("step".into(), self.state.step.to_string());
        meta.insert(
            "q_scale_bits".into(),
            self.state.q_scale.to_bits().to_string(),
        );
        meta.insert(
            "nonfinite_in_row".into(),
            self.state.nonfinite_in_row.to_string(),
        );
        meta.insert("skipped_total".into(), self.state.skipped_total.to_string());
        meta.insert("model_config".into(), self.model.config_json());
        meta.insert(
            "train_config".into(),
            serde_json::to_string(&self.cfg).expect("config serializes"),
        );
        self.model
            .params()
            .save(&tmp.join("params.safetensors"), &meta)?;
        self.opt
            .save(&tmp.join("adam.safetensors"), self.model.params())?;
        if fin.exists() {
            std::fs::remove_dir_all(&fin).map_err(|e| io_err(&fin, e))?;
        }
        std::fs::rename(&tmp, &fin).map_err(|e| io_err(&fin, e))?;
        let latest = self.dir.join("latest");
        let latest_tmp = self.dir.join("latest.tmp");
        std::fs::write(&latest_tmp, &name).map_err(|e| io_err(&latest_tmp, e))?;
        std::fs::rename(&latest_tmp, &latest).map_err(|e| io_err(&latest, e))?;
        for entry in std::fs::read_dir(&self.dir).map_err(|e| io_err(&self.dir, e))? {
            let entry = entry.map_err(|e| io_err(&self.dir, e))?;
            let n = entry.file_name().to_string_lossy().to_string();
            if n.starts_with("ckpt-") && n != name {
                std::fs::remove_dir_all(entry.path()).map_err(|e| io_err(&entry.path(), e))?;
            }
        }
        Ok(())
    }

    /// Loads the latest checkpoint if there is one, and drops the log rows past the step it
    /// resumes from (all of them when there is no checkpoint: a run killed before its first
    /// checkpoint starts again at step 1).
    fn resume(&mut self) -> Result<()> {
        let latest = self.dir.join("latest");
        if latest.exists() {
            self.load_checkpoint(&latest)?;
        }
        self.truncate_log()
    }

    fn load_checkpoint(&mut self, latest: &Path) -> Result<()> {
        let name = std::fs::read_to_string(latest).map_err(|e| io_err(latest, e))?;
        let ck = self.dir.join(name.trim());
        let params = ck.join("params.safetensors");
        let meta = self.model.params_mut().load(&params)?;
        self.opt
            .load(&ck.join("adam.safetensors"), self.model.params())?;
        let field = |k: &str| -> Result<u64> {
            meta.get(k)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| WmError::CheckpointMetadata {
                    path: params.clone(),
                    key: k.to_string(),
                })
        };
        self.state = RunState {
            step: field("step")?,
            q_scale: f32::from_bits(field("q_scale_bits")? as u32),
            nonfinite_in_row: field("nonfinite_in_row")? as u32,
            skipped_total: field("skipped_total")?,
        };
        // A finished run loaded again (to use the model) is not a resume.
        if self.finished() {
            tracing::debug!(step = self.state.step, checkpoint = %ck.display(), "finished checkpoint loaded");
        } else {
            tracing::info!(checkpoint = %ck.display(), "resumed from step {}", self.state.step);
        }
        Ok(())
    }

    /// Keeps the header and the rows of steps up to the current one in `losses.csv`.
    fn truncate_log(&self) -> Result<()> {
        let log = self.dir.join("losses.csv");
        if !log.exists() {
            return Ok(());
        }
        let text = std::fs::read_to_string(&log).map_err(|e| io_err(&log, e))?;
        let kept: Vec<&str> = text
            .lines()
            .enumerate()
            .filter(|(i, l)| {
                *i == 0
                    || l.split(',')
                        .next()
                        .and_then(|s| s.parse::<u64>().ok())
                        .is_some_and(|s| s <= self.state.step)
            })
            .map(|(_, l)| l)
            .collect();
        let tmp = self.dir.join("losses.csv.tmp");
        std::fs::write(&tmp, kept.join("\n") + "\n").map_err(|e| io_err(&tmp, e))?;
        std::fs::rename(&tmp, &log).map_err(|e| io_err(&log, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{FeatureDims, WmConfig};
    use crate::testutil::SyntheticSource;

    fn model_cfg() -> WmConfig {
        WmConfig {
            dims: FeatureDims::morph_schema(4),
            ..WmConfig::tiny()
        }
    }

    fn train_cfg(steps: u64) -> TrainConfig {
        TrainConfig {
            steps,
            batch_size: 4,
            paired_batch_size: 2,
            horizon: 2,
            lr: 1e-3,
            checkpoint_every: 2,
            seed: 17,
            ..TrainConfig::default()
        }
    }

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("graphop-wm-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn bits(t: &Trainer<GraphOpWm>) -> Vec<u32> {
        t.model()
            .params()
            .iter()
            .flat_map(|(_, _, v)| v.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            .collect()
    }

    #[test]
    fn a_killed_run_resumes_to_bit_identical_parameters() {
        let (a, b) = (tmpdir("resume-a"), tmpdir("resume-b"));
        let mut src = SyntheticSource::new();
        let mut straight =
            Trainer::new(GraphOpWm::new(model_cfg(), 3).unwrap(), train_cfg(6), &a).unwrap();
        straight.run(&mut src, |_| {}).unwrap();
        // Interrupted after step 3 (checkpoint at 2), then restarted with the same command.
        let mut first =
            Trainer::new(GraphOpWm::new(model_cfg(), 3).unwrap(), train_cfg(6), &b).unwrap();
        for _ in 0..3 {
            first.step(&mut src).unwrap();
        }
        drop(first);
        let mut resumed =
            Trainer::new(GraphOpWm::new(model_cfg(), 3).unwrap(), train_cfg(6), &b).unwrap();
        assert_eq!(resumed.step_count(), 2);
        resumed.run(&mut src, |_| {}).unwrap();
        assert_eq!(resumed.step_count(), 6);
        assert_eq!(bits(&straight), bits(&resumed));
        let log = std::fs::read_to_string(b.join("losses.csv")).unwrap();
        let steps: Vec<&str> = log
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(
            steps,
            ["1", "2", "3", "4", "5", "6"],
            "rows past the checkpoint are dropped on resume"
        );
        assert_eq!(
            std::fs::read_to_string(b.join("latest")).unwrap(),
            "ckpt-000000006"
        );
        let _ = (std::fs::remove_dir_all(&a), std::fs::remove_dir_all(&b));
    }

    #[test]
    fn regression_a_run_killed_before_its_first_checkpoint_logs_each_step_once() {
        let dir = tmpdir("killed-early");
        let mut src = SyntheticSource::new();
        // Checkpoints every 2 steps: killed after step 1, before the first one.
        let mut first =
            Trainer::new(GraphOpWm::new(model_cfg(), 3).unwrap(), train_cfg(4), &dir).unwrap();
        first.step(&mut src).unwrap();
        drop(first);
        let mut again =
            Trainer::new(GraphOpWm::new(model_cfg(), 3).unwrap(), train_cfg(4), &dir).unwrap();
        assert_eq!(again.step_count(), 0);
        again.run(&mut src, |_| {}).unwrap();
        let log = std::fs::read_to_string(dir.join("losses.csv")).unwrap();
        let steps: Vec<&str> = log
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(steps, ["1", "2", "3", "4"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn non_finite_losses_are_skipped_then_abort_the_run() {
        let dir = tmpdir("nan");
        let mut src = SyntheticSource::new();
        src.poison = true;
        let cfg = TrainConfig {
            max_nonfinite_in_row: 3,
            ..train_cfg(10)
        };
        let mut t = Trainer::new(GraphOpWm::new(model_cfg(), 3).unwrap(), cfg, &dir).unwrap();
        // The first step fits the feature statistics (finite: only rewards are poisoned);
        // the trained parameters must stay untouched by skipped steps.
        let trained = |t: &Trainer<GraphOpWm>| -> Vec<u32> {
            let m = t.model();
            m.trained_params()
                .into_iter()
                .flat_map(|id| {
                    m.params()
                        .get(id)
                        .data()
                        .iter()
                        .map(|x| x.to_bits())
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        let before = trained(&t);
        for k in 1..=2 {
            let r = t.step(&mut src).unwrap();
            assert!(r.skipped && r.step == k);
        }
        assert_eq!(
            trained(&t),
            before,
            "skipped steps leave the parameters untouched"
        );
        let err = t.step(&mut src).unwrap_err();
        assert!(err.is_diverged(), "{err}");
        assert_eq!(
            err.to_string(),
            "training diverged: 3 non-finite losses in a row at step 3"
        );
        assert_eq!(t.skipped_total(), 3);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn train_config_is_validated() {
        let cfg = TrainConfig {
            horizon: 0,
            ..TrainConfig::default()
        };
        assert_eq!(
            cfg.validate().unwrap_err().to_string(),
            "config field `train.horizon`: must be at least 1"
        );
    }
}
