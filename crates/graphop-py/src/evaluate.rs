//! A Python predictor scored on one split of a profile by the benchmark itself
//! (`graphop_bench::external`): the family's data prepared as `bench-splits` prepares it,
//! each variant's rollout starts handed to Python, the predictions turned into the same
//! `metrics.csv` rows and aggregated as the report aggregates them.

use std::path::PathBuf;

use graphop_bench::csv::Row;
use graphop_bench::external::{self, SplitScoring};
use graphop_bench::profile::Profile;
use pyo3::prelude::*;
use pyo3::types::PyByteArray;

use crate::assets::{profile_text, split_table};
use crate::dataset::parse_split;
use crate::error::{BindingError, Result};
use crate::splits::family_model;

/// One `metrics.csv` row handed to Python: family, split, variant, model, seed, metric,
/// horizon, value, and the row's CSV line as `metrics.csv` writes it.
type PyRow = (
    String,
    String,
    String,
    String,
    u64,
    String,
    usize,
    f64,
    String,
);

fn py_row(r: Row) -> PyRow {
    let line = r.line();
    (
        r.family, r.split, r.variant, r.model, r.seed, r.metric, r.horizon, r.value, line,
    )
}

fn le_bytes(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// One split of a family prepared for scoring (`graphop.evaluate` drives it).
#[pyclass(frozen, module = "graphop._graphop")]
pub struct RustScoring {
    inner: SplitScoring,
}

/// The query of one variant handed to Python: variant id, (starts, horizon, obs_dim,
/// action_dim, nq, nv), the start segments and steps, then the little-endian f64 bytes of
/// the observations, actions, qpos and qvel at the starts.
type PyQuery<'py> = (
    String,
    (usize, usize, usize, usize, usize, usize),
    (Vec<usize>, Vec<usize>),
    [Bound<'py, PyByteArray>; 4],
);

#[pymethods]
impl RustScoring {
    /// `split` of `family` in `profile` (an embedded profile's name or a TOML file), its data
    /// reused from or collected into the results directory `results_dir` (the layout of
    /// `bench-splits --out`).
    #[new]
    #[pyo3(signature = (family, split, profile, results_dir))]
    fn new(
        py: Python<'_>,
        family: &str,
        split: &str,
        profile: &str,
        results_dir: PathBuf,
    ) -> PyResult<RustScoring> {
        let prepare = || -> Result<SplitScoring> {
            let split = parse_split(split)?;
            let (text, origin) = profile_text(profile)?;
            let profile = Profile::parse(&text, &origin)?;
            let (_, model) = family_model(family)?;
            let table = split_table()?;
            Ok(SplitScoring::prepare(
                profile,
                &table,
                model,
                split,
                &results_dir,
            )?)
        };
        Ok(RustScoring {
            inner: py.detach(prepare)?,
        })
    }

    /// The family's name.
    #[getter]
    fn family(&self) -> &str {
        self.inner.family()
    }

    /// The profile's horizons.
    #[getter]
    fn horizons(&self) -> Vec<usize> {
        self.inner.horizons().to_vec()
    }

    /// The ids of the split's evaluated variants, in the benchmark's order.
    #[getter]
    fn variants(&self) -> Vec<String> {
        self.inner.variants()
    }

    /// What the predictor is shown of the `index`-th variant (see `PyQuery`).
    fn query<'py>(&self, py: Python<'py>, index: usize) -> PyResult<PyQuery<'py>> {
        let q = py
            .detach(|| self.inner.query(index))
            .map_err(BindingError::from)?;
        let n = q.starts.len();
        let dims = (
            n,
            q.horizon,
            q.obs_dim,
            q.action_dim,
            q.qpos.len() / n.max(1),
            q.qvel.len() / n.max(1),
        );
        let starts = (
            q.starts.iter().map(|s| s.segment).collect(),
            q.starts.iter().map(|s| s.step).collect(),
        );
        let bytes = [&q.observations, &q.actions, &q.qpos, &q.qvel]
            .map(|values| PyByteArray::new(py, &le_bytes(values)));
        Ok((q.variant, dims, starts, bytes))
    }

    /// The rows of `model` (seed `seed`) on the `index`-th variant at `horizons`, from the
    /// predicted observations as little-endian f64 bytes (`starts × horizon × obs_dim`).
    #[pyo3(signature = (index, model, seed, predicted, horizons))]
    fn score(
        &self,
        py: Python<'_>,
        index: usize,
        model: &str,
        seed: u64,
        predicted: &[u8],
        horizons: Vec<usize>,
    ) -> PyResult<Vec<PyRow>> {
        if !predicted.len().is_multiple_of(8) {
            return Err(BindingError::Request(format!(
                "{} prediction bytes are not a whole number of float64 values",
                predicted.len()
            ))
            .into());
        }
        let values: Vec<f64> = predicted
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("chunks of 8")))
            .collect();
        let rows = py
            .detach(|| self.inner.score(index, model, seed, &values, &horizons))
            .map_err(BindingError::from)?;
        Ok(rows.into_iter().map(py_row).collect())
    }
}

/// Per horizon `(horizon, IQM, low, high)` of the rows of one family, split and model (as
/// `RustScoring.score` returns them), exactly as `report.md`'s error table aggregates them.
#[pyfunction]
pub fn summarize(py: Python<'_>, rows: Vec<PyRow>) -> PyResult<Vec<(usize, f64, f64, f64)>> {
    let rows: Vec<Row> = rows
        .into_iter()
        .map(
            |(family, split, variant, model, seed, metric, horizon, value, _)| Row {
                family,
                split,
                variant,
                model,
                seed,
                metric,
                horizon,
                value,
            },
        )
        .collect();
    let summary = py
        .detach(|| external::summary(&rows))
        .map_err(BindingError::from)?;
    Ok(summary
        .into_iter()
        .map(|(h, ci)| (h, ci.point, ci.lo, ci.hi))
        .collect())
}
