//! The diagnostics of paper Sections 4.4 and 4.5, computed per family after training:
//!
//! - **Operator swap** (Sec. 4.4, "Operator-swap analysis"): one dynamic state, the operators
//!   of controlled morphology variants. For every state drawn from the base variant's dataset
//!   and its recorded action, each model predicts the next observation on the base variant
//!   and on each controlled variant (only the morphology input changes), anchored at the
//!   current observation as in the open-loop evaluation (`o_0 + D(z_1) − D(z_0)`); the
//!   simulator steps both variants from the same `qpos`, `qvel` under the same action. The model's induced
//!   change is compared with the simulator's: cosine similarity and relative magnitude, both
//!   in the observation space scaled by the training-split std. For GraphOp-WM the encoder and
//!   the basis take no static input, so `Z` and `B̄` are the same on every variant and the
//!   change is exactly `D(Z + A_k B̄) − D(Z + A_0 B̄)` (checked: the tokens must be
//!   bit-identical across variants). A caveat of holding `qpos` fixed: a longer leg at the
//!   base's joint angles puts the foot lower, so link-length swaps include contact
//!   penetration the simulator resolves in that step.
//! - **Transition-Jacobian spectrum** (Sec. 4.5, "retained only if numerical
//!   transition-Jacobian diagnostics show a rapidly decaying residual spectrum"): the
//!   simulator's one-step increment Jacobian `∂(x_{t+1} − x_t)/∂x_t` over `x = (qpos[1..],
//!   qvel)` by central finite differences, its coordinates grouped by the body their joint
//!   moves (graphop-morph's graph nodes; the root joints belong to the root). The local part
//!   (blocks of one body) and the graph-supported part (blocks of parent–child pairs) are
//!   removed; the singular values of the residual, divided by the increment Jacobian's
//!   Frobenius norm, are the spectrum. The same decomposition is applied to each graph
//!   model's latent increment Jacobian `∂(z_{t+1} − z_t)/∂z_t` through `WorldModel::next`
//!   (tokens grouped by body).
//!
//! Rule: diagnostics use each model's run on the `train` split with the profile's first seed.
//! The base variant is the training morphology nearest the canonical one (normalized space);
//! the controlled variants change one quantity of the base to each of four values: the
//! midpoint of the low extrapolation range, both ends of the training envelope and the
//! midpoint of the high extrapolation range (Table `tab:morphology_splits`). [`STATES`] states
//! of the base variant's dataset, spread over its segments and steps, serve both diagnostics.
//!
//! Rows (split [`DIAGNOSTIC_SPLIT`]) are cached under `out/diagnostics/<family>.csv` by a
//! content key of the runs and data they come from.

mod differences;
mod jacobian;
mod models;
mod setup;
mod spectrum;
mod swap;

use std::path::{Path, PathBuf};

use graphop_morph::MorphologyGraph;
use graphop_splits::{Split, Variant, sha256_hex};

pub use setup::controlled_values;
pub use spectrum::{BlockStructure, Decomposition, Spectrum, decompose, singular_values, spectrum};
pub use swap::{ChangeAgreement, agreement};

use crate::csv::{self, Row};
use crate::error::{Result, ResultExt as _};
use crate::pipeline::{self, FamilyData};
use crate::profile::{ModelKind, ModelSpec, Profile};
use jacobian::{model_spectrum, simulator_spectrum};
use models::{Loaded, load_model, run_key, sees_morphology};
use setup::Setup;
use swap::operator_swap;

/// The `split` of every diagnostic row.
pub const DIAGNOSTIC_SPLIT: &str = "diagnostic";

/// The `model` of rows measured on the simulator alone.
pub const SIMULATOR: &str = "simulator";

/// States per family (both diagnostics).
pub const STATES: usize = 8;

/// Relative central-difference step of the simulator Jacobian: `h_i = STEP · max(1, |x_i|)`.
pub const SIM_STEP: f64 = 1e-6;

/// Relative central-difference step of a model's latent Jacobian (single precision).
pub const MODEL_STEP: f32 = 1e-3;

/// Each Jacobian is also taken with this many times the step; the relative change between the
/// two is reported as `spectrum:fd_step_change` (small: the differences are converged).
pub const STEP_RATIO: f64 = 10.0;

/// Version of the diagnostic definitions, part of the cache key.
const VERSION: &str = "graphop-diagnostics-v3";

/// The training split diagnostics are run on.
const TRAINING: Split = Split::Train;

/// The rows of one family's diagnostics under way, with what every row names.
struct Ctx<'a> {
    data: &'a FamilyData,
    base: &'a Variant,
    seed: u64,
    rows: Vec<Row>,
}

impl Ctx<'_> {
    pub(super) fn push(
        &mut self,
        variant: &str,
        model: &str,
        metric: &str,
        horizon: usize,
        value: f64,
    ) {
        self.rows.push(Row {
            family: self.data.family.clone(),
            split: DIAGNOSTIC_SPLIT.into(),
            variant: variant.into(),
            model: model.into(),
            seed: self.seed,
            metric: metric.into(),
            horizon,
            value,
        });
    }

    pub(super) fn push_spectrum(
        &mut self,
        model: &str,
        spectra: &[Spectrum],
        checks: &[(f64, f64)],
        rank: usize,
    ) {
        let base = self.base.id.clone();
        #[allow(clippy::cast_precision_loss)]
        let n = spectra.len() as f64;
        let mean = |f: &dyn Fn(&Spectrum) -> f64| spectra.iter().map(f).sum::<f64>() / n;
        for (i, name) in ["local_share", "graph_share", "residual_share"]
            .iter()
            .enumerate()
        {
            let v = mean(&|s| s.shares[i]);
            self.push(&base, model, &format!("spectrum:{name}"), 0, v);
        }
        let v = mean(&|s| s.top_rank_energy);
        self.push(&base, model, "spectrum:topr_energy", rank, v);
        let len = spectra[0].normalized_sv.len();
        for k in 0..len {
            let vals: Vec<f64> = spectra.iter().map(|s| s.normalized_sv[k]).collect();
            let mean = vals.iter().sum::<f64>() / n;
            let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = vals.iter().copied().fold(0.0, f64::max);
            self.push(&base, model, "spectrum:sv", k + 1, mean);
            self.push(&base, model, "spectrum:sv_min", k + 1, lo);
            self.push(&base, model, "spectrum:sv_max", k + 1, hi);
        }
        let worst = |f: fn(&(f64, f64)) -> f64| checks.iter().map(f).fold(0.0, f64::max);
        self.push(&base, model, "spectrum:fd_step_change", 0, worst(|c| c.0));
        self.push(&base, model, "spectrum:fd_asymmetry", 0, worst(|c| c.1));
        self.push(&base, model, "spectrum:states", 0, n);
    }
}

fn cache_path(out: &Path, family: &str, name: &str) -> PathBuf {
    out.join("diagnostics")
        .join(family)
        .join(format!("{name}.csv"))
}

fn store(path: &Path, key: &str, rows: &[Row]) -> Result<()> {
    crate::pipeline::write_rows(path, key, rows)
}

/// The family's morphology and simulator rows: the `multiplier:*` / `override:*` rows of every
/// variant of the split set and of the diagnostic variants, the simulator's operator-swap
/// change sizes and its transition-Jacobian spectrum (cached under
/// `out/diagnostics/<family>/simulator.csv`).
pub fn family_rows(profile: &Profile, data: &FamilyData, out: &Path) -> Result<Vec<Row>> {
    let mut rows = csv::multiplier_rows(&data.family, &data.set.variants, None);
    let setup = Setup::new(profile, data)?;
    let path = cache_path(out, &data.family, SIMULATOR);
    let key = sha256_hex(&setup.key);
    if let Some(cached) = cached(&path, &key) {
        tracing::info!(family = %data.family, "simulator diagnostics reused");
        rows.extend(cached);
        return Ok(rows);
    }
    let mut ctx = setup.ctx(profile.seeds[0]);
    ctx.rows = csv::multiplier_rows(
        &data.family,
        std::iter::once(&setup.base).chain(&setup.controlled),
        Some(DIAGNOSTIC_SPLIT),
    );
    let sim = setup.sim_changes()?;
    for (k, v) in setup.controlled.iter().enumerate() {
        let zero: Vec<Vec<f64>> = sim[k].iter().map(|c| vec![0.0; c.len()]).collect();
        let a = agreement(&zero, &sim[k])?;
        ctx.push(&v.id, SIMULATOR, "opswap:sim_change", 1, a.sim_rms);
    }
    simulator_spectrum(&mut ctx, &setup.prepared[0], &setup.states, setup.rank)?;
    store(&path, &key, &ctx.rows)?;
    rows.extend(ctx.rows);
    Ok(rows)
}

/// A model's diagnostic rows (operator swap for models that see the morphology, latent
/// spectrum for graph models) from its run on `train`; empty unless `seed` is the profile's
/// first seed. Cached under `out/diagnostics/<family>/<model>.csv`.
pub fn model_rows(
    profile: &Profile,
    data: &FamilyData,
    spec: &ModelSpec,
    seed: u64,
    out: &Path,
) -> Result<Vec<Row>> {
    if seed != profile.seeds[0]
        || !(sees_morphology(spec.kind) || matches!(spec.kind, ModelKind::Graphop | ModelKind::Gnn))
    {
        return Ok(Vec::new());
    }
    let dir = pipeline::run_dir(out, &data.family, TRAINING, &spec.name, seed);
    let run =
        run_key(&dir).with_context(|| format!("{}: diagnostics of {}", data.family, spec.name))?;
    let setup = Setup::new(profile, data)?;
    let path = cache_path(out, &data.family, &spec.name);
    let key = sha256_hex(&format!("{}{run}\n", setup.key));
    if let Some(cached) = cached(&path, &key) {
        tracing::info!(family = %data.family, model = %spec.name, "model diagnostics reused");
        return Ok(cached);
    }
    let mut loaded = Loaded {
        spec: spec.clone(),
        model: load_model(spec, &dir, profile.train.steps)
            .with_context(|| format!("{}: model {}", data.family, spec.name))?,
    };
    let mut ctx = setup.ctx(seed);
    if sees_morphology(spec.kind) {
        operator_swap(&mut ctx, &setup, &mut loaded)?;
    }
    if matches!(spec.kind, ModelKind::Graphop | ModelKind::Gnn) {
        let graph = MorphologyGraph::from_mjcf_str(&setup.prepared[0].mjcf)
            .with_context(|| format!("graph of {}", setup.base.id))?;
        let r = spec.rank.unwrap_or(setup.rank);
        model_spectrum(
            &mut ctx,
            &mut loaded,
            &setup.prepared[0],
            &graph,
            setup.base_data,
            r,
        )?;
    }
    store(&path, &key, &ctx.rows)?;
    Ok(ctx.rows)
}

fn cached(path: &Path, key: &str) -> Option<Vec<Row>> {
    crate::pipeline::cached_rows(path, key).ok().flatten()
}
