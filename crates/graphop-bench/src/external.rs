//! Scoring a world model that lives outside the workspace (a Python callable through
//! graphop-py, for example a PyTorch model) on one split of a profile, through the
//! benchmark's own scoring path (`pipeline::Scoring`): the same variants, rollout starts,
//! recorded actions, horizons, training-split std and `nmse` rows as the Rust models and the
//! references, and the report's aggregation over them ([`summary`]).
//!
//! [`SplitScoring::prepare`] builds the family's data as `bench-splits` does
//! ([`pipeline::prepare_family_model`], reusing the caches of an output directory), a
//! [`Query`] is what the predictor is shown of one variant, and [`SplitScoring::score`]
//! turns its predicted observations into `metrics.csv` rows.

use std::path::Path;

use graphop_splits::{ConfidenceInterval, FamilyModel, Split, SplitTable, VariantDataset};

use crate::csv::Row;
use crate::error::{Result, ensure};
use crate::evaluate::{self, Start};
use crate::pipeline::{self, FamilyData, Scoring};
use crate::profile::Profile;
use crate::{Timings, report};

/// One split of a family, prepared for scoring predictions of its variants.
pub struct SplitScoring {
    profile: Profile,
    data: FamilyData,
    split: Split,
}

/// What a predictor is shown of one variant: where each rollout starts and the recorded
/// actions it is rolled under. Arrays are row-major, one row per start.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    /// The variant's id.
    pub variant: String,
    /// The rollout starts (segment and step of the variant's dataset).
    pub starts: Vec<Start>,
    /// Steps per rollout (the profile's longest horizon).
    pub horizon: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// The recorded observation at each start (`starts × obs_dim`).
    pub observations: Vec<f64>,
    /// The recorded actions of the `horizon` steps after each start
    /// (`starts × horizon × action_dim`).
    pub actions: Vec<f64>,
    /// The recorded `qpos` at each start (`starts × nq`).
    pub qpos: Vec<f64>,
    /// The recorded `qvel` at each start (`starts × nv`).
    pub qvel: Vec<f64>,
}

impl SplitScoring {
    /// The data of `fm`'s family as `bench-splits` prepares it into `out` (datasets,
    /// variants' MJCF and normalizers reused from, or written to, `out/data/<family>/` and
    /// `out/mjcf/<family>/`), and `split` of it. The family must be one of the profile's and
    /// the split must have variants.
    pub fn prepare(
        profile: Profile,
        table: &SplitTable,
        fm: FamilyModel,
        split: Split,
        out: &Path,
    ) -> Result<SplitScoring> {
        let family = fm.family().to_string();
        ensure!(
            profile.families.contains(&family),
            "profile `{}` has families {:?}, not {family}",
            profile.name,
            profile.families
        );
        let data =
            pipeline::prepare_family_model(&profile, table, fm, out, &mut Timings::default())?;
        pipeline::check_training(&data)?;
        ensure!(
            data.datasets.split(split).next().is_some(),
            "profile `{}` has no {split} variants for {family}",
            profile.name
        );
        Ok(SplitScoring {
            profile,
            data,
            split,
        })
    }

    /// The family's name.
    pub fn family(&self) -> &str {
        &self.data.family
    }

    /// The profile's horizons (those of its `metrics.csv` rows).
    pub fn horizons(&self) -> &[usize] {
        &self.profile.eval.horizons
    }

    /// The split's evaluated variants, in the benchmark's order.
    fn datasets(&self) -> Vec<&VariantDataset> {
        self.data.datasets.split(self.split).collect()
    }

    /// The ids of the split's evaluated variants, in the benchmark's order.
    pub fn variants(&self) -> Vec<String> {
        self.datasets()
            .iter()
            .map(|d| d.info().id.clone())
            .collect()
    }

    fn dataset(&self, variant: usize) -> Result<&VariantDataset> {
        let datasets = self.datasets();
        let n = datasets.len();
        datasets.into_iter().nth(variant).ok_or_else(|| {
            crate::BenchError::Invalid(format!("variant index {variant}: the split has {n}"))
        })
    }

    /// What the predictor is shown of the split's `variant`-th variant.
    pub fn query(&self, variant: usize) -> Result<Query> {
        let d = self.dataset(variant)?;
        let scoring = Scoring::of(&self.profile, d)?;
        let a = &d.data;
        let mut q = Query {
            variant: d.info().id.clone(),
            starts: scoring.starts.clone(),
            horizon: scoring.horizon,
            obs_dim: a.obs_dim,
            action_dim: a.action_dim,
            observations: Vec::with_capacity(scoring.starts.len() * a.obs_dim),
            actions: Vec::with_capacity(scoring.starts.len() * scoring.horizon * a.action_dim),
            qpos: Vec::with_capacity(scoring.starts.len() * a.nq),
            qvel: Vec::with_capacity(scoring.starts.len() * a.nv),
        };
        for &s in &scoring.starts {
            q.observations
                .extend_from_slice(evaluate::observation(a, s, 0));
            for t in 0..scoring.horizon {
                q.actions.extend_from_slice(evaluate::action(a, s, t));
            }
            let (qpos, qvel) = evaluate::state(a, s);
            q.qpos.extend_from_slice(qpos);
            q.qvel.extend_from_slice(qvel);
        }
        Ok(q)
    }

    /// The `nmse` rows of `model` (seed `seed`) on the `variant`-th variant at `horizons`:
    /// `predicted` (`starts × horizon × obs_dim`, the observations `1..=horizon` after each
    /// start of [`Self::query`]) scored as the benchmark scores its models.
    pub fn score(
        &self,
        variant: usize,
        model: &str,
        seed: u64,
        predicted: &[f64],
        horizons: &[usize],
    ) -> Result<Vec<Row>> {
        let d = self.dataset(variant)?;
        let scoring = Scoring::of(&self.profile, d)?;
        let od = d.data.obs_dim;
        let expected = scoring.starts.len() * scoring.horizon * od;
        ensure!(
            predicted.len() == expected,
            "variant {}: {} predicted values, expected {} starts × {} steps × {od} = {expected}",
            d.info().id,
            predicted.len(),
            scoring.starts.len(),
            scoring.horizon
        );
        scoring.rows(&self.data, model, seed, predicted, horizons)
    }
}

/// Per horizon, in increasing order, the IQM and 95 % interval of `rows` (one family, split
/// and model) exactly as the report's error table aggregates them.
pub fn summary(rows: &[Row]) -> Result<Vec<(usize, ConfidenceInterval)>> {
    let Some(first) = rows.first() else {
        return Ok(Vec::new());
    };
    ensure!(
        rows.iter().all(|r| r.family == first.family
            && r.split == first.split
            && r.model == first.model
            && r.metric == first.metric),
        "a summary takes the rows of one family, split, model and metric"
    );
    let mut horizons: Vec<usize> = rows.iter().map(|r| r.horizon).collect();
    horizons.sort_unstable();
    horizons.dedup();
    horizons
        .into_iter()
        .map(|h| {
            let at: Vec<&Row> = rows.iter().filter(|r| r.horizon == h).collect();
            Ok((
                h,
                report::error_interval(&at, &first.family, &first.split, &first.model, h)?,
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_change_from_the_queries_scores_as_the_benchmark_and_summarizes_as_the_report() {
        let root = crate::test_root();
        let profile = Profile::load(&root.join("data/profiles/smoke.toml")).unwrap();
        let table = SplitTable::from_path(root.join("data/splits.toml")).unwrap();
        let fm = FamilyModel::load(&table, "hopper", root.join("data/models")).unwrap();
        let out = std::env::temp_dir().join(format!("graphop-external-{}", std::process::id()));
        let split = Split::Extrapolation;
        let s = SplitScoring::prepare(profile.clone(), &table, fm, split, &out).unwrap();
        let expected: Vec<Row> = pipeline::no_change_rows(&profile, &s.data)
            .unwrap()
            .into_iter()
            .filter(|r| r.split == split.to_string())
            .collect();

        let mut rows = Vec::new();
        for (i, id) in s.variants().iter().enumerate() {
            let q = s.query(i).unwrap();
            assert_eq!(&q.variant, id);
            let n = q.starts.len();
            assert_eq!(q.actions.len(), n * q.horizon * q.action_dim);
            // "No change": every future observation is the start's.
            let predicted: Vec<f64> = q
                .observations
                .chunks_exact(q.obs_dim)
                .flat_map(|o| o.repeat(q.horizon))
                .collect();
            rows.extend(
                s.score(
                    i,
                    pipeline::NO_CHANGE,
                    profile.seeds[0],
                    &predicted,
                    s.horizons(),
                )
                .unwrap(),
            );
            let err = s.score(i, "short", 0, &predicted[1..], s.horizons());
            assert!(err.unwrap_err().chain().contains(id.as_str()));
        }
        assert!(!rows.is_empty());
        assert_eq!(rows, expected);

        // The summary is what report.md prints for the model.
        report::write(&out, &rows).unwrap();
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        let cells: String = summary(&rows)
            .unwrap()
            .iter()
            .map(|(_, ci)| {
                format!(
                    " {} [{}, {}] | – |",
                    report::fmt(ci.point),
                    report::fmt(ci.lo),
                    report::fmt(ci.hi)
                )
            })
            .collect();
        let line = format!("| {} | 1 |{cells}", pipeline::NO_CHANGE);
        assert!(md.lines().any(|l| l == line), "no line {line:?} in\n{md}");
        assert!(s.query(s.variants().len()).is_err());
        std::fs::remove_dir_all(&out).unwrap();
    }
}
