//! Open-loop H-step prediction error of a world model on one variant's dataset, through the
//! `WorldModel` trait only: encode the observation `o_0` at each rollout's start, roll the
//! latent under the recorded actions, and predict every future observation as the decoded
//! change added to the observed start, `ô_h = o_0 + D(ẑ_h) − D(z_0)` (the same for every
//! model; the decoders are trained on exactly these increments, so the prediction is not
//! floored by the decoder's reconstruction error of `o_0`). Scored with graphop-splits'
//! `h_step_errors` (each dimension divided by its training-split std).
//!
//! Rollouts start at several points along each recorded segment ([`starts`]): evenly spaced
//! steps `t_k = ⌊k (L − H) / (n − 1)⌋`, `k = 0..n`, of each of the first `segments`
//! segments (`n = 1`: step 0 only), so a model is scored on the states a trajectory reaches
//! later (mid-gait, mid-fall), not only on freshly reset ones.

use crate::error::{Result, ResultExt as _, ensure};
use graphop_morph::{Segment, SegmentBatch};
use graphop_sim::Task;
use graphop_splits::{HorizonError, Rollouts, SegmentArrays, VariantDataset, h_step_errors};
use graphop_tensor::Tensor;
use graphop_wm::{MorphologyBatch, ObservationBatch, WorldModel};

/// Where one open-loop rollout starts: a recorded segment and a step of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Start {
    /// The segment of the variant's dataset.
    pub segment: usize,
    /// The step of that segment the rollout starts from.
    pub step: usize,
}

/// The rollout starts of a dataset ([module docs](self)): `per_segment` evenly spaced steps
/// in `0..=L − horizon` of each of the first `segments` segments, segment-major.
pub fn starts(
    arrays: &SegmentArrays,
    segments: usize,
    per_segment: usize,
    horizon: usize,
) -> Result<Vec<Start>> {
    ensure!(
        segments <= arrays.segments && horizon <= arrays.steps && per_segment >= 1,
        "dataset has {} segments of {} steps, evaluation asks {segments} × {per_segment} starts of {horizon} steps",
        arrays.segments,
        arrays.steps
    );
    let room = arrays.steps - horizon;
    ensure!(
        per_segment == 1 || per_segment <= room + 1,
        "{per_segment} starts per segment do not fit {} steps at horizon {horizon}",
        arrays.steps
    );
    Ok((0..segments)
        .flat_map(|segment| {
            (0..per_segment).map(move |k| Start {
                segment,
                step: if per_segment == 1 {
                    0
                } else {
                    k * room / (per_segment - 1)
                },
            })
        })
        .collect())
}

/// The recorded row (state index) of step `t` after `start`.
fn state_row(arrays: &SegmentArrays, start: Start, t: usize) -> usize {
    start.segment * arrays.states() + start.step + t
}

/// The recorded observation at step `t` after `start`.
pub fn observation(arrays: &SegmentArrays, start: Start, t: usize) -> &[f64] {
    let (r, od) = (state_row(arrays, start, t), arrays.obs_dim);
    &arrays.observations[r * od..(r + 1) * od]
}

/// The recorded action of step `t` after `start`.
pub fn action(arrays: &SegmentArrays, start: Start, t: usize) -> &[f64] {
    let (r, a) = (
        start.segment * arrays.steps + start.step + t,
        arrays.action_dim,
    );
    &arrays.actions[r * a..(r + 1) * a]
}

/// The recorded `(qpos, qvel)` at `start`.
pub fn state(arrays: &SegmentArrays, start: Start) -> (&[f64], &[f64]) {
    let r = state_row(arrays, start, 0);
    (
        &arrays.qpos[r * arrays.nq..(r + 1) * arrays.nq],
        &arrays.qvel[r * arrays.nv..(r + 1) * arrays.nv],
    )
}

/// The true observations `1..=horizon` after every start (`starts × horizon × obs_dim`).
fn truth(arrays: &SegmentArrays, starts: &[Start], horizon: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(starts.len() * horizon * arrays.obs_dim);
    for &s in starts {
        for t in 1..=horizon {
            out.extend_from_slice(observation(arrays, s, t));
        }
    }
    out
}

/// The rollouts a model predicts from every start of `dataset`.
pub fn predict(
    model: &mut dyn WorldModel,
    task: Task,
    dataset: &VariantDataset,
    starts: &[Start],
    horizon: usize,
) -> Result<Vec<f64>> {
    let arrays = &dataset.data;
    let segs: Vec<Segment> = starts
        .iter()
        .map(|s| graphop_splits::segment(&task.spec(), arrays, s.segment, s.step, horizon, 0))
        .collect();
    let batch =
        SegmentBatch::from_segments(vec![arrays.statics.clone()], &segs, horizon, arrays.obs_dim)
            .context("packing the evaluation batch")?;
    let morphology = MorphologyBatch::of_segments(&batch)?;
    let ctx = model.prepare(&morphology)?;
    let obs = ObservationBatch::of_segments(&batch, 0)?;
    let mut z = model.encode(&ctx, &obs)?;
    let (g, a, od) = (starts.len(), arrays.action_dim, arrays.obs_dim);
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
    let mut out = Vec::with_capacity(g * horizon * od);
    for (s, &start) in starts.iter().enumerate() {
        let o0 = observation(arrays, start, 0);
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

/// The "no change" reference: every future observation predicted equal to the start's.
pub fn no_change(dataset: &VariantDataset, starts: &[Start], horizon: usize) -> Vec<f64> {
    let arrays = &dataset.data;
    let mut out = Vec::with_capacity(starts.len() * horizon * arrays.obs_dim);
    for &s in starts {
        for _ in 0..horizon {
            out.extend_from_slice(observation(arrays, s, 0));
        }
    }
    out
}

/// H-step errors of `predicted` rollouts against the dataset's recorded ones.
pub fn score(
    predicted: &[f64],
    dataset: &VariantDataset,
    starts: &[Start],
    horizon: usize,
    std: &[f64],
    horizons: &[usize],
) -> Result<Vec<HorizonError>> {
    let od = dataset.data.obs_dim;
    let true_rollouts = truth(&dataset.data, starts, horizon);
    let p = Rollouts::new(predicted, starts.len(), horizon, od)?;
    let t = Rollouts::new(&true_rollouts, starts.len(), horizon, od)?;
    h_step_errors(&p, &t, std, horizons)
        .with_context(|| format!("scoring variant {}", dataset.info().id))
}
