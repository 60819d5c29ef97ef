//! What knowing morphology is worth: simulator reference rows, scored exactly like a model's.
//!
//! Every reference predicts the same rollouts a model predicts (the same starts of each
//! evaluated variant's dataset, the same recorded normalized actions) as the increment of a
//! MuJoCo rollout added to the recorded start, `ô_h = o_0 + (o'_h − o'_0)`, and is scored
//! with the same metric:
//!
//! - [`SIM_TRUE`]: MuJoCo with the variant itself, restored from the dataset's stored state.
//!   From a start at step 0 the stored `(qpos, qvel)` is everything MuJoCo steps from (the
//!   solver's warm start is zero after a reset), so the simulated steps are the recorded
//!   ones bit for bit and only the rounding of `o_0 + (o'_h − o'_0)` remains (below 1e-24
//!   in nmse, tested). Later starts lack the stored warm start, which only changes where the
//!   contact solver starts iterating; the error stays at the solver's tolerance (tested
//!   below 1e-6).
//! - [`SIM_BLIND`]: the mean over every training morphology of MuJoCo's prediction, each
//!   from the aligned pose of the start ([`graphop_sim::Aligner`]). Under squared error
//!   this mean is the best any predictor can do that sees the state and actions but not the
//!   morphology and was trained on this set: a model below it must be using morphology.
//! - [`SIM_NEAREST`]: MuJoCo with the training morphology nearest to the variant in the
//!   normalized multiplier space (graphop-splits' distance).
//! - [`SIM_CANONICAL`]: MuJoCo with the canonical model.
//!
//! A `topology` variant has more joints than every training morphology, so its state cannot
//! be carried onto them: it gets [`SIM_TRUE`] only, and the report says "n/a" for the other
//! three.

use std::sync::Arc;

use graphop_sim::{Aligner, Env as _, EnvConfig, LocomotionEnv, Model, Task};
use graphop_splits::{Morphology, Multipliers, Split, VariantDataset};
use rayon::prelude::*;

use crate::csv::Row;
use crate::error::{Result, ResultExt as _, ensure};
use crate::evaluate::{self, Start};
use crate::pipeline::{FamilyData, Scoring};
use crate::profile::Profile;
use crate::progress::{Counts, Work};

/// The variant's own simulator from the stored state (must score 0).
pub const SIM_TRUE: &str = "sim-true";
/// The mean of the training morphologies' simulators: the morphology-blind floor.
pub const SIM_BLIND: &str = "sim-blind";
/// The nearest training morphology's simulator.
pub const SIM_NEAREST: &str = "sim-nearest-train";
/// The canonical model's simulator.
pub const SIM_CANONICAL: &str = "sim-canonical";

/// A compiled morphology a reference simulates.
struct Simulator {
    id: String,
    morphology: Morphology,
    model: Arc<Model>,
}

impl Simulator {
    fn compile(data: &FamilyData, id: &str, morphology: &Morphology) -> Result<Simulator> {
        let mjcf = data.family_model.variant_mjcf(morphology)?;
        let model = Model::from_xml_str(&mjcf).with_context(|| format!("compiling {id}"))?;
        Ok(Simulator {
            id: id.to_string(),
            morphology: morphology.clone(),
            model: Arc::new(model),
        })
    }
}

/// The environment a reference rollout runs in: no termination, no reset noise, no limit.
fn env_config() -> EnvConfig {
    EnvConfig {
        terminate_when_unhealthy: false,
        reset_noise: false,
        max_episode_steps: None,
        features: false,
        // Scored in the datasets' observation layout (no contact forces).
        contact_forces_in_observation: false,
    }
}

/// MuJoCo's rollout on `to` from the aligned counterpart of each start, as predicted
/// observations `o_0 + (o'_h − o'_0)` (`starts × horizon × obs`). With `aligner` `None` the
/// stored state is restored as it is (the variant's own model).
fn simulate(
    task: Task,
    to: &Arc<Model>,
    mut aligner: Option<&mut Aligner>,
    dataset: &VariantDataset,
    starts: &[Start],
    horizon: usize,
) -> Result<Vec<f64>> {
    let arrays = &dataset.data;
    let mut env = LocomotionEnv::new(task, to.clone(), env_config())?;
    let mut out = Vec::with_capacity(starts.len() * horizon * arrays.obs_dim);
    for &start in starts {
        let (qpos, qvel) = evaluate::state(arrays, start);
        let first = match aligner.as_deref_mut() {
            Some(a) => {
                let s = a.align(qpos, qvel)?;
                env.reset_to_state(&s.qpos, &s.qvel)?
            }
            None => env.reset_to_state(qpos, qvel)?,
        };
        let o0 = evaluate::observation(arrays, start, 0);
        let mut last = first.vector.clone();
        for t in 0..horizon {
            let step = env.step(evaluate::action(arrays, start, t))?;
            // A diverged simulator keeps its last finite observation (and says so).
            if step.diverged {
                tracing::warn!(variant = dataset.info().id, "reference simulator diverged");
            } else {
                last = step.observation.vector;
            }
            out.extend(
                o0.iter()
                    .zip(&last)
                    .zip(&first.vector)
                    .map(|((o, x), x0)| o + (x - x0)),
            );
        }
    }
    Ok(out)
}

/// The same rollouts on every simulator of `from`, averaged.
fn mean_prediction(
    task: Task,
    own: &Arc<Model>,
    from: &[&Simulator],
    dataset: &VariantDataset,
    starts: &[Start],
    horizon: usize,
) -> Result<Vec<f64>> {
    let mut sum: Vec<f64> = Vec::new();
    for sim in from {
        let mut aligner = Aligner::new(own.clone(), sim.model.clone())?;
        let p = simulate(
            task,
            &sim.model,
            Some(&mut aligner),
            dataset,
            starts,
            horizon,
        )
        .with_context(|| format!("simulating on {}", sim.id))?;
        if sum.is_empty() {
            sum = p;
        } else {
            sum.iter_mut().zip(&p).for_each(|(s, x)| *s += x);
        }
    }
    let n = from.len() as f64;
    sum.iter_mut().for_each(|s| *s /= n);
    Ok(sum)
}

/// The four references' predictions on one evaluated variant (on a topology variant the
/// variant's own simulator only).
fn predictions(
    data: &FamilyData,
    simulators: &References,
    dataset: &VariantDataset,
    starts: &[Start],
    horizon: usize,
) -> Result<Vec<(&'static str, Vec<f64>)>> {
    let variant = data.variant(&dataset.info().id)?;
    let own = Simulator::compile(data, &variant.id, &variant.morphology)?;
    let task = data.task;
    let truth = simulate(task, &own.model, None, dataset, starts, horizon)?;
    if variant.morphology.extra_links() > 0 {
        return Ok(vec![(SIM_TRUE, truth)]);
    }
    let training = simulators.training(variant.split.training_split());
    ensure!(
        !training.is_empty(),
        "no {} morphologies",
        variant.split.training_split()
    );
    let distance = |s: &Simulator| {
        data.table
            .distance(&data.set.groups, &variant.morphology, &s.morphology)
    };
    let nearest = *training
        .iter()
        .min_by(|a, b| distance(a).total_cmp(&distance(b)))
        .expect("training is not empty");
    Ok(vec![
        (SIM_TRUE, truth),
        (
            SIM_BLIND,
            mean_prediction(task, &own.model, &training, dataset, starts, horizon)?,
        ),
        (
            SIM_NEAREST,
            mean_prediction(task, &own.model, &[nearest], dataset, starts, horizon)?,
        ),
        (
            SIM_CANONICAL,
            mean_prediction(
                task,
                &own.model,
                &[&simulators.canonical],
                dataset,
                starts,
                horizon,
            )?,
        ),
    ])
}

/// The compiled training morphologies of every training split, and the canonical model.
struct References {
    train: Vec<(Split, Simulator)>,
    canonical: Simulator,
}

impl References {
    fn compile(data: &FamilyData) -> Result<References> {
        let mut train = Vec::new();
        for v in data.set.variants.iter().filter(|v| v.split.is_training()) {
            train.push((v.split, Simulator::compile(data, &v.id, &v.morphology)?));
        }
        let canonical = Morphology::from_multipliers(Multipliers::CANONICAL)?;
        Ok(References {
            train,
            canonical: Simulator::compile(data, "canonical", &canonical)?,
        })
    }

    fn training(&self, split: Split) -> Vec<&Simulator> {
        self.train
            .iter()
            .filter(|t| t.0 == split)
            .map(|t| &t.1)
            .collect()
    }
}

/// The `sim-*` rows of a family on every evaluated variant of every split (one seed: the
/// profile's first, like the other references).
pub fn rows(profile: &Profile, data: &FamilyData) -> Result<Vec<Row>> {
    let simulators = References::compile(data)?;
    let work = Work::start(
        "references",
        &data.family,
        "variants",
        Counts::Own,
        data.datasets.variants.len() as u64,
        0,
    );
    let per_variant: Vec<Vec<Row>> = data
        .datasets
        .variants
        .par_iter()
        .map(|d| -> Result<Vec<Row>> {
            let scoring = Scoring::of(profile, d)?;
            let mut rows = Vec::new();
            for (name, predicted) in
                predictions(data, &simulators, d, &scoring.starts, scoring.horizon)
                    .with_context(|| format!("simulator references on variant {}", d.info().id))?
            {
                rows.extend(scoring.rows(
                    data,
                    name,
                    profile.seeds[0],
                    &predicted,
                    &profile.eval.horizons,
                )?);
            }
            work.inc();
            Ok(rows)
        })
        .collect::<Result<_>>()?;
    work.finish();
    Ok(per_variant.into_iter().flatten().collect())
}
