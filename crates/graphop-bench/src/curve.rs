//! Learning curves: the held-out error of a model while it trains.
//!
//! At every checkpoint step (and the last) the model in training is scored on the held-out
//! variants of its training split (every test split that trains on it) at the headline
//! horizon, exactly as the final evaluation scores it. The rows (metric `curve@<step>`,
//! horizon [`HEADLINE_HORIZON`]) are kept in the run directory's `curve.csv`, rewritten
//! atomically after each point; a resumed run keeps the points up to its checkpoint and
//! recomputes the later ones, so a killed run neither loses nor duplicates a point.

use std::path::{Path, PathBuf};

use graphop_splits::write_atomic;
use graphop_wm::WorldModel;

use crate::csv::{self, Row};
use crate::error::{Result, ResultExt as _};
use crate::headline::HEADLINE_HORIZON;
use crate::pipeline::{Cell, Scoring, eval_splits};
use crate::profile::Profile;

/// The metric prefix of learning-curve rows.
pub const CURVE: &str = "curve@";

/// The training step of a learning-curve row, if it is one.
pub fn step_of(row: &Row) -> Option<u64> {
    row.metric.strip_prefix(CURVE)?.parse().ok()
}

/// Whether step `step` of a run of `steps` with checkpoints every `every` is a curve point.
pub fn is_point(step: u64, every: u64, steps: u64) -> bool {
    step == steps || (every > 0 && step.is_multiple_of(every))
}

/// The learning curve of one training run.
pub struct Curve {
    path: PathBuf,
    rows: Vec<Row>,
}

impl Curve {
    /// The curve stored in `run_dir`, keeping only the points at or before `resumed_step`.
    pub fn load(run_dir: &Path, resumed_step: u64) -> Result<Curve> {
        let path = run_dir.join("curve.csv");
        let rows = match std::fs::read_to_string(&path) {
            Ok(text) => csv::parse(&text, &path.display().to_string())?
                .into_iter()
                .filter(|r| step_of(r).is_some_and(|s| s <= resumed_step))
                .collect(),
            Err(_) => Vec::new(),
        };
        Ok(Curve { path, rows })
    }

    /// Whether the curve has its point at `step`.
    pub fn has(&self, step: u64) -> bool {
        self.rows.iter().any(|r| step_of(r) == Some(step))
    }

    /// Scores `model` at training step `step` and stores the point.
    pub fn record(
        &mut self,
        profile: &Profile,
        cell: &Cell<'_>,
        step: u64,
        model: &mut dyn WorldModel,
    ) -> Result<()> {
        let horizon = HEADLINE_HORIZON.min(profile.max_horizon());
        let held_out = eval_splits(cell)
            .into_iter()
            .filter(|d| !d.info().split.is_training());
        for d in held_out {
            let scoring = Scoring {
                horizon,
                ..Scoring::of(profile, d)?
            };
            let predicted = scoring
                .predict(model, cell.data.task)
                .with_context(|| format!("{}: curve at step {step}", cell.label()))?;
            for mut row in scoring.rows(
                cell.data,
                &cell.spec.name,
                cell.seed,
                &predicted,
                &[horizon],
            )? {
                row.metric = format!("{CURVE}{step}");
                self.rows.push(row);
            }
        }
        write_atomic(&self.path, csv::render(&self.rows).as_bytes())
            .with_context(|| format!("writing {}", self.path.display()))
    }

    /// The stored rows, in step order.
    pub fn into_rows(self) -> Vec<Row> {
        self.rows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_are_the_checkpoints_and_the_last_step() {
        let points: Vec<u64> = (1..=1000).filter(|&s| is_point(s, 400, 1000)).collect();
        assert_eq!(points, vec![400, 800, 1000]);
    }

    #[test]
    fn a_curve_row_names_its_step() {
        let row = Row {
            family: "hopper".into(),
            split: "extrapolation".into(),
            variant: "v".into(),
            model: "graphop".into(),
            seed: 0,
            metric: format!("{CURVE}800"),
            horizon: 10,
            value: 0.5,
        };
        assert_eq!(step_of(&row), Some(800));
        assert_eq!(
            step_of(&Row {
                metric: "nmse".into(),
                ..row
            }),
            None
        );
    }
}
