//! Trained models loaded back from their run directories.

use std::path::Path;

use graphop_wm::baselines::{GnnWm, MlpWm, MlpWmConfig};
use graphop_wm::trainer::Trainable;
use graphop_wm::{GraphOpWm, WmConfig, WorldModel};

use crate::error::{BenchError, Result, ResultExt as _, ensure, invalid};
use crate::profile::{ModelKind, ModelSpec, Profile};

/// A trained model loaded from its run directory.
pub(super) struct Loaded {
    pub(super) spec: ModelSpec,
    pub(super) model: Box<dyn WorldModel>,
}

pub(super) fn run_key(dir: &Path) -> Result<String> {
    let path = dir.join("key.txt");
    Ok(std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?
        .trim()
        .to_string())
}

/// Loads the finished checkpoint of a run: the model configuration from the checkpoint's
/// metadata, the parameters from its safetensors file.
pub(super) fn load_model(spec: &ModelSpec, dir: &Path, steps: u64) -> Result<Box<dyn WorldModel>> {
    let latest = dir.join("latest");
    let name = std::fs::read_to_string(&latest)
        .with_context(|| format!("cannot read {}", latest.display()))?;
    let params = dir.join(name.trim()).join("params.safetensors");
    let (_, meta) = graphop_tensor::io::load_tensors(&params)
        .with_context(|| format!("reading {}", params.display()))?;
    let field = |k: &str| {
        meta.get(k)
            .ok_or_else(|| invalid!("{}: metadata `{k}` is missing", params.display()))
    };
    let step: u64 = field("step")?.parse().context("metadata `step`")?;
    ensure!(
        step >= steps,
        "{}: checkpoint at step {step}, the profile trains {steps}",
        params.display()
    );
    let config = field("model_config")?;
    fn with_params<M: Trainable + WorldModel + 'static>(
        mut m: M,
        params: &Path,
    ) -> Result<Box<dyn WorldModel>> {
        Trainable::params_mut(&mut m)
            .load(params)
            .with_context(|| format!("loading {}", params.display()))?;
        Ok(Box::new(m))
    }
    let bad = |e: serde_json::Error| BenchError::Context {
        context: format!("{}: metadata `model_config`", params.display()),
        source: Box::new(e.into()),
    };
    match spec.kind {
        ModelKind::Graphop => {
            let cfg: WmConfig = serde_json::from_str(config).map_err(bad)?;
            with_params(GraphOpWm::new(cfg, 0)?, &params)
        }
        ModelKind::Gnn => {
            let cfg: WmConfig = serde_json::from_str(config).map_err(bad)?;
            with_params(GnnWm::new(cfg, 0)?, &params)
        }
        ModelKind::Mlp | ModelKind::MlpContext => {
            let cfg: MlpWmConfig = serde_json::from_str(config).map_err(bad)?;
            with_params(MlpWm::new(cfg, 0)?, &params)
        }
    }
}

/// Whether a model kind sees the morphology (the flat MLP does not: its swap is zero).
pub(super) fn sees_morphology(kind: ModelKind) -> bool {
    kind != ModelKind::Mlp
}

/// The rank r whose top-r residual energy is reported: the first graphop model's rank.
pub(super) fn report_rank(profile: &Profile) -> usize {
    profile
        .models
        .iter()
        .find(|m| m.kind == ModelKind::Graphop)
        .and_then(|m| m.rank)
        .unwrap_or_else(|| WmConfig::reference().rank)
}
