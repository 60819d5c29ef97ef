//! Open-loop H-step prediction error of a world model on one variant's dataset, through the
//! `WorldModel` trait only: encode the first observation `o_0` of each rollout, roll the
//! latent under the recorded actions, and predict every future observation as the decoded
//! change added to the observed start, `ô_h = o_0 + D(ẑ_h) − D(z_0)` (the same for every
//! model; the decoders are trained on exactly these increments, so the prediction is not
//! floored by the decoder's reconstruction error of `o_0`). Scored with graphop-splits'
//! `h_step_errors` (each dimension divided by its training-split std).

use crate::error::{Result, ResultExt as _, ensure};
use graphop_morph::{Segment, SegmentBatch};
use graphop_sim::Task;
use graphop_splits::{HorizonError, Rollouts, SegmentArrays, VariantDataset, h_step_errors};
use graphop_tensor::Tensor;
use graphop_wm::{MorphologyBatch, ObservationBatch, WorldModel};

/// Segment `index` of `arrays` from step 0 over `horizon` steps, on graph 0.
fn segment(task: Task, arrays: &SegmentArrays, index: usize, horizon: usize) -> Segment {
    graphop_splits::source::segment(&task.spec(), arrays, index, 0, horizon, 0)
}

/// The true observations `1..=horizon` of the first `segments` segments (`segments × horizon ×
/// obs_dim`).
fn truth(arrays: &SegmentArrays, segments: usize, horizon: usize) -> Vec<f64> {
    let (k, od) = (arrays.states(), arrays.obs_dim);
    let mut out = Vec::with_capacity(segments * horizon * od);
    for s in 0..segments {
        for t in 1..=horizon {
            let r = s * k + t;
            out.extend_from_slice(&arrays.observations[r * od..(r + 1) * od]);
        }
    }
    out
}

/// The rollouts a model predicts for the first `segments` segments of `dataset`.
pub fn predict(
    model: &mut dyn WorldModel,
    task: Task,
    dataset: &VariantDataset,
    segments: usize,
    horizon: usize,
) -> Result<Vec<f64>> {
    let arrays = &dataset.data;
    ensure!(
        segments <= arrays.segments && horizon <= arrays.steps,
        "dataset of {} has {} segments of {} steps, evaluation asks {segments} of {horizon}",
        dataset.info().id,
        arrays.segments,
        arrays.steps
    );
    let segs: Vec<Segment> = (0..segments)
        .map(|s| segment(task, arrays, s, horizon))
        .collect();
    let batch =
        SegmentBatch::from_segments(vec![arrays.statics.clone()], &segs, horizon, arrays.obs_dim)
            .context("packing the evaluation batch")?;
    let morphology = MorphologyBatch::of_segments(&batch)?;
    let ctx = model.prepare(&morphology)?;
    let obs = ObservationBatch::of_segments(&batch, 0)?;
    let mut z = model.encode(&ctx, &obs)?;
    let (g, a, od) = (segments, arrays.action_dim, arrays.obs_dim);
    let start = model.decode(&ctx, &z)?;
    ensure!(
        start.shape() == (g, od),
        "model {} decodes to [{} x {}], expected [{g} x {od}]",
        model.name(),
        start.rows(),
        start.cols()
    );
    // The decoded change D(ẑ_t) − D(z_0) of every step.
    let mut steps: Vec<Vec<f32>> = Vec::with_capacity(horizon);
    for t in 0..horizon {
        let actions = Tensor::from_slice(g, a, &batch.actions()[t * g * a..(t + 1) * g * a])?;
        z = model.next(&ctx, &z, &actions)?;
        let decoded = model.decode(&ctx, &z)?;
        ensure!(
            decoded.shape() == (g, od),
            "model {} decodes to [{} x {}], expected [{g} x {od}]",
            model.name(),
            decoded.rows(),
            decoded.cols()
        );
        steps.push(
            decoded
                .data()
                .iter()
                .zip(start.data())
                .map(|(d, d0)| d - d0)
                .collect(),
        );
    }
    // ô_h = o_0 + (D(ẑ_h) − D(z_0)), with o_0 the recorded start in f64.
    let k = arrays.states();
    let mut out = Vec::with_capacity(g * horizon * od);
    for s in 0..g {
        let o0 = &arrays.observations[s * k * od..(s * k + 1) * od];
        for step in &steps {
            out.extend(
                step[s * od..(s + 1) * od]
                    .iter()
                    .zip(o0)
                    .map(|(&inc, &o)| o + f64::from(inc)),
            );
        }
    }
    Ok(out)
}

/// The "no change" reference: every future observation predicted equal to the first.
pub fn no_change(dataset: &VariantDataset, segments: usize, horizon: usize) -> Vec<f64> {
    let arrays = &dataset.data;
    let (k, od) = (arrays.states(), arrays.obs_dim);
    let mut out = Vec::with_capacity(segments * horizon * od);
    for s in 0..segments {
        let r = s * k;
        for _ in 0..horizon {
            out.extend_from_slice(&arrays.observations[r * od..(r + 1) * od]);
        }
    }
    out
}

/// H-step errors of `predicted` rollouts against the dataset's recorded ones.
pub fn score(
    predicted: &[f64],
    dataset: &VariantDataset,
    segments: usize,
    horizon: usize,
    std: &[f64],
    horizons: &[usize],
) -> Result<Vec<HorizonError>> {
    let od = dataset.data.obs_dim;
    let true_rollouts = truth(&dataset.data, segments, horizon);
    let p = Rollouts::new(predicted, segments, horizon, od)?;
    let t = Rollouts::new(&true_rollouts, segments, horizon, od)?;
    h_step_errors(&p, &t, std, horizons)
        .with_context(|| format!("scoring variant {}", dataset.info().id))
}
