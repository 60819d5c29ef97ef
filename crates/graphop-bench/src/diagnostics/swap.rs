//! The operator swap (paper Sec. 4.4): a model's induced change of the next observation
//! compared with the simulator's.

use graphop_tensor::Tensor;
use graphop_wm::MorphologyBatch;

use super::Ctx;
use super::models::Loaded;
use super::setup::{Setup, action_tensor, observation_batch};
use crate::error::{Result, ResultExt as _, ensure};
use crate::profile::ModelKind;

/// Agreement of a model's induced changes with the simulator's over a set of states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangeAgreement {
    /// Cosine of the stacked change vectors (all states); `None` when either is zero.
    pub cosine: Option<f64>,
    /// Median over states of the per-state cosine; `None` when no state has both nonzero.
    pub median_cosine: Option<f64>,
    /// `‖Δ_model‖ / ‖Δ_sim‖` of the stacked vectors.
    pub magnitude_ratio: f64,
    /// RMS of the simulator's change per observation dimension.
    pub sim_rms: f64,
    /// RMS of the model's change per observation dimension.
    pub model_rms: f64,
}

/// Compares per-state change vectors (`model[s]`, `sim[s]` of equal lengths).
pub fn agreement(model: &[Vec<f64>], sim: &[Vec<f64>]) -> Result<ChangeAgreement> {
    ensure!(
        model.len() == sim.len() && !sim.is_empty(),
        "{} model and {} simulator change vectors",
        model.len(),
        sim.len()
    );
    let (mut dot, mut mm, mut ss, mut count) = (0.0, 0.0, 0.0, 0usize);
    let mut per_state = Vec::new();
    for (m, s) in model.iter().zip(sim) {
        ensure!(m.len() == s.len(), "change vectors of unequal length");
        let d: f64 = m.iter().zip(s).map(|(a, b)| a * b).sum();
        let nm: f64 = m.iter().map(|a| a * a).sum();
        let ns: f64 = s.iter().map(|a| a * a).sum();
        if nm > 0.0 && ns > 0.0 {
            per_state.push(d / (nm * ns).sqrt());
        }
        dot += d;
        mm += nm;
        ss += ns;
        count += s.len();
    }
    ensure!(ss > 0.0, "the simulator shows no change at any state");
    per_state.sort_by(f64::total_cmp);
    let median = match per_state.len() {
        0 => None,
        n if n % 2 == 1 => Some(per_state[n / 2]),
        n => Some(0.5 * (per_state[n / 2 - 1] + per_state[n / 2])),
    };
    #[allow(clippy::cast_precision_loss)] // a few hundred numbers
    let per_dim = count as f64;
    Ok(ChangeAgreement {
        cosine: (mm > 0.0).then(|| dot / (mm * ss).sqrt()),
        median_cosine: median,
        magnitude_ratio: (mm / ss).sqrt(),
        sim_rms: (ss / per_dim).sqrt(),
        model_rms: (mm / per_dim).sqrt(),
    })
}

/// The change `(a − b) / std` per observation dimension, in units of the training-split std.
pub(super) fn scaled_change(a: &[f64], b: &[f64], std: &[f64]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .zip(std)
        .map(|((x, y), s)| (x - y) / s)
        .collect()
}

/// The operator-swap rows of one model: per controlled variant, the cosine, median cosine
/// and magnitude ratio of its induced change against the simulator's.
pub(super) fn operator_swap(ctx: &mut Ctx<'_>, setup: &Setup<'_>, l: &mut Loaded) -> Result<()> {
    let sim_change = setup.sim_changes()?;
    let obs = observation_batch(setup.base_data)?;
    let actions = action_tensor(&setup.states)?;
    let g = setup.states.len();
    let mut predictions: Vec<Vec<Vec<f64>>> = Vec::with_capacity(setup.prepared.len());
    let mut tokens0: Option<Tensor> = None;
    for p in &setup.prepared {
        let graphs = vec![&p.statics; g];
        let mb = MorphologyBatch::from_static_graphs(&graphs)?;
        let mctx = l.model.prepare(&mb)?;
        let z = l.model.encode(&mctx, &obs)?;
        if l.spec.kind == ModelKind::Graphop {
            match &tokens0 {
                None => tokens0 = Some(z.tokens.clone()),
                Some(t0) => ensure!(
                    t0.data() == z.tokens.data(),
                    "{}: GraphOp-WM tokens depend on the morphology (information separation broken)",
                    l.spec.name
                ),
            }
        }
        // The benchmark's prediction of the next observation, anchored at the current one
        // (`o_0 + D(z_1) − D(z_0)`, as the open-loop evaluation); `o_0` is shared by every
        // variant and cancels in the change, so `D(z_1) − D(z_0)` is kept.
        let next = l.model.next(&mctx, &z, &actions)?;
        let d1 = l.model.decode(&mctx, &next)?;
        let d0 = l.model.decode(&mctx, &z)?;
        let od = d1.cols();
        predictions.push(
            d1.data()
                .chunks_exact(od)
                .zip(d0.data().chunks_exact(od))
                .map(|(a, b)| {
                    a.iter()
                        .zip(b)
                        .map(|(x, y)| f64::from(*x) - f64::from(*y))
                        .collect()
                })
                .collect(),
        );
    }
    let name = l.spec.name.clone();
    for (k, v) in setup.controlled.iter().enumerate() {
        let model_change: Vec<Vec<f64>> = predictions[k + 1]
            .iter()
            .zip(&predictions[0])
            .map(|(a, b)| scaled_change(a, b, &setup.std))
            .collect();
        let a = agreement(&model_change, &sim_change[k])
            .with_context(|| format!("operator swap on variant {}", v.id))?;
        if let Some(c) = a.cosine {
            ctx.push(&v.id, &name, "opswap:cosine", 1, c);
        }
        if let Some(c) = a.median_cosine {
            ctx.push(&v.id, &name, "opswap:cosine_median", 1, c);
        }
        ctx.push(&v.id, &name, "opswap:magnitude_ratio", 1, a.magnitude_ratio);
        ctx.push(&v.id, &name, "opswap:model_change", 1, a.model_rms);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_of_known_changes() {
        let sim = vec![vec![1.0, 0.0], vec![0.0, 2.0]];
        let same = agreement(&sim, &sim).unwrap();
        assert!((same.cosine.unwrap() - 1.0).abs() < 1e-12);
        assert!((same.magnitude_ratio - 1.0).abs() < 1e-12);
        let flipped: Vec<Vec<f64>> = sim
            .iter()
            .map(|v| v.iter().map(|x| -0.5 * x).collect())
            .collect();
        let a = agreement(&flipped, &sim).unwrap();
        assert!((a.cosine.unwrap() + 1.0).abs() < 1e-12);
        assert!((a.magnitude_ratio - 0.5).abs() < 1e-12);
        assert_eq!(a.median_cosine, Some(-1.0));
        let zero = vec![vec![0.0, 0.0]; 2];
        let z = agreement(&zero, &sim).unwrap();
        assert_eq!(
            (z.cosine, z.median_cosine, z.magnitude_ratio),
            (None, None, 0.0)
        );
        assert!(agreement(&sim, &zero).is_err());
        assert!(agreement(&sim[..1], &sim).is_err());
    }
}
