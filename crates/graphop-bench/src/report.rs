//! `report.md` and `figures/*.svg` from the rows of `metrics.csv` alone.
//!
//! Aggregation rule (the rliable convention): for each family, split, model and horizon, the
//! values of every variant (morphology) and training seed are pooled and summarized by the
//! interquartile mean; its 95 % confidence interval is a percentile stratified bootstrap with
//! the variants as strata and the seeds resampled within each variant.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Result, ResultExt as _};
use graphop_splits::{ConfidenceInterval, Split, iqm_with_ci, write_atomic};

use super::csv::Row;
use super::csv::{MULTIPLIER, NO_MODEL, OVERRIDE, factor_of};
use super::diagnostics::{DIAGNOSTIC_SPLIT, SIMULATOR};
use super::figures::{
    self, Curve, ModelPoints, MultiplierPanel, SpectrumCurve, SwapCurve, VariantPoint,
};
use super::pipeline::derive_seed;
use super::references::{SIM_BLIND, SIM_CANONICAL, SIM_NEAREST};
use graphop_splits::Quantity;

/// Bootstrap replicates of every interval.
pub const REPLICATES: usize = 2000;

/// The model every ratio is taken against, when present.
pub const REFERENCE_MODEL: &str = "mlp-context";

/// Distinct values in first-appearance order.
pub(crate) fn distinct<'a>(rows: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in rows {
        if !out.iter().any(|o| o == r) {
            out.push(r.to_string());
        }
    }
    out
}

/// Splits in the benchmark's order, then any unknown names.
pub(crate) fn split_order(names: Vec<String>) -> Vec<String> {
    let mut out: Vec<String> = Split::ALL
        .iter()
        .map(|s| s.to_string())
        .filter(|s| names.contains(s))
        .collect();
    let known = out.clone();
    out.extend(names.into_iter().filter(|n| !known.contains(n)));
    out
}

/// The IQM with its interval of one (family, split, model, metric, horizon) cell.
pub(crate) fn aggregate(rows: &[&Row], label: &str) -> Result<ConfidenceInterval> {
    let variants = distinct(rows.iter().map(|r| r.variant.as_str()));
    let strata: Vec<Vec<f64>> = variants
        .iter()
        .map(|v| {
            rows.iter()
                .filter(|r| &r.variant == v)
                .map(|r| r.value)
                .collect()
        })
        .collect();
    iqm_with_ci(&strata, REPLICATES, 0.95, derive_seed(0, label))
        .with_context(|| format!("aggregating {label}"))
}

/// The IQM with its interval of one entry of the error table: the rows of one family,
/// split, model and horizon `h`.
pub(crate) fn error_interval(
    rows: &[&Row],
    family: &str,
    split: &str,
    model: &str,
    h: usize,
) -> Result<ConfidenceInterval> {
    aggregate(rows, &format!("{family}/{split}/{model}/{h}"))
}

pub(crate) fn fmt(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e4) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

/// Writes `dir/report.md` and `dir/figures/*.svg` from `rows`, titled by the directory's
/// name (`results/standard` → `standard`), so that the same rows give the same report
/// wherever the directory is.
pub fn write(dir: &Path, rows: &[Row]) -> Result<()> {
    let figures_dir = dir.join("figures");
    std::fs::create_dir_all(&figures_dir)?;
    let mut md = String::new();
    let name = dir.file_name().unwrap_or(dir.as_os_str());
    writeln!(md, "# Benchmark report: `{}`\n", name.to_string_lossy())?;
    let headlines = super::headline::compute(rows)?;
    super::headline::summary(&mut md, &figures_dir, &headlines)?;
    writeln!(
        md,
        "Metric `nmse`: open-loop H-step prediction error in the gymnasium observation layout \
         (qpos without the root's horizontal position — x for the planar robots, x and y for \
         Swimmer and Ant — then qvel), each dimension divided by its training-split std, squared and \
         averaged over dimensions and rollouts of a variant.\n\n\
         Aggregation rule: per family, split, model and horizon the values of all variants \
         (morphologies) and seeds are pooled and summarized by the interquartile mean (IQM); \
         the 95 % interval is a percentile stratified bootstrap ({REPLICATES} replicates) with \
         variants as strata and seeds resampled within each variant (rliable). `ratio` is the \
         model's IQM divided by the IQM of `{REFERENCE_MODEL}` at the same horizon (< 1: \
         better). `{}` predicts every future observation equal to the first one. With a \
         single seed an interval has zero width: the variants are fixed strata and only \
         seeds are resampled.\n",
        super::pipeline::NO_CHANGE
    )?;
    super::headline::write(&mut md, &figures_dir, rows, &headlines)?;
    writeln!(md, "{}", RULES)?;
    for family in distinct(rows.iter().map(|r| r.family.as_str())) {
        family_section(&mut md, &figures_dir, &family, rows)?;
    }
    write_atomic(&dir.join("report.md"), md.as_bytes())
        .with_context(|| format!("writing {}", dir.join("report.md").display()))?;
    Ok(())
}

/// One family's section: an error table and figure per split, then the multiplier figures,
/// planning, operator swap, spectrum and training log.
fn family_section(md: &mut String, figures_dir: &Path, family: &str, rows: &[Row]) -> Result<()> {
    writeln!(md, "## {family}\n")?;
    let fam: Vec<&Row> = rows.iter().filter(|r| r.family == family).collect();
    let with_errors = distinct(
        fam.iter()
            .filter(|r| r.metric == "nmse")
            .map(|r| r.split.as_str()),
    );
    let models = distinct(
        fam.iter()
            .filter(|r| r.metric == "nmse")
            .map(|r| r.model.as_str()),
    );
    for split in split_order(with_errors) {
        let cell: Vec<&Row> = fam
            .iter()
            .copied()
            .filter(|r| r.split == split && r.metric == "nmse")
            .collect();
        split_section(md, figures_dir, family, &split, &cell)?;
        if split == Split::Topology.name() {
            not_applicable(md, &cell, &models)?;
        }
    }
    multiplier_figures(md, figures_dir, family, &fam)?;
    planning(md, family, &fam)?;
    operator_swap(md, figures_dir, family, &fam)?;
    spectrum(md, figures_dir, family, &fam)?;
    crate::training_log::section(md, family, &fam)
}

/// A model's row of a split's error table: its name, seed count and one interval per
/// horizon.
type ModelIntervals = (String, usize, Vec<ConfidenceInterval>);

/// One split's error table (IQM, 95 % interval and ratio to the reference model per
/// horizon) and its error-versus-horizon figure; `cell` holds the split's `nmse` rows.
fn split_section(
    md: &mut String,
    figures_dir: &Path,
    family: &str,
    split: &str,
    cell: &[&Row],
) -> Result<()> {
    let mut horizons: Vec<usize> = cell.iter().map(|r| r.horizon).collect();
    horizons.sort_unstable();
    horizons.dedup();
    let variants = distinct(cell.iter().map(|r| r.variant.as_str())).len();
    writeln!(md, "### {family} / {split} ({variants} variants)\n")?;
    let mut header = String::from("| model | seeds |");
    let mut rule = String::from("|---|---|");
    for h in &horizons {
        write!(header, " H={h} IQM [95 % CI] | ratio |")?;
        rule.push_str("---|---|");
    }
    writeln!(md, "{header}\n{rule}")?;
    let table = distinct(cell.iter().map(|r| r.model.as_str()))
        .iter()
        .map(|m| model_intervals(cell, family, split, m, &horizons))
        .collect::<Result<Vec<_>>>()?;
    let reference = table
        .iter()
        .find(|(m, _, _)| m == REFERENCE_MODEL)
        .map(|(_, _, c)| c.clone());
    for (m, seeds, cis) in &table {
        writeln!(md, "{}", table_line(m, *seeds, cis, reference.as_deref())?)?;
    }
    let curves: Vec<Curve> = table
        .iter()
        .map(|(m, _, cis)| Curve {
            model: m.clone(),
            points: horizons.iter().copied().zip(cis.iter().copied()).collect(),
        })
        .collect();
    let name = format!("error_vs_horizon_{family}_{split}.svg");
    figures::error_vs_horizon(
        &figures_dir.join(&name),
        &format!("{family} / {split}"),
        &curves,
    )?;
    writeln!(md, "\n![{family} {split}](figures/{name})\n")?;
    Ok(())
}

/// The models and references of the family that have no rows on the `topology` split, each
/// named with the reason (the MLPs' widths are fixed by the training topology; the simulator
/// references but `sim-true` carry the state onto training morphologies, none of which has
/// the appended link).
fn not_applicable(md: &mut String, cell: &[&Row], models: &[String]) -> Result<()> {
    let missing: Vec<&String> = models
        .iter()
        .filter(|m| !cell.iter().any(|r| &r.model == *m))
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let carried = [SIM_BLIND, SIM_NEAREST, SIM_CANONICAL];
    writeln!(md, "| model | topology |\n|---|---|")?;
    for m in missing {
        let reason = if carried.contains(&m.as_str()) {
            "n/a: no training morphology has the appended link to carry the state onto"
        } else {
            "n/a: input and output widths fixed by the training topology"
        };
        writeln!(md, "| {m} | {reason} |")?;
    }
    writeln!(md)?;
    Ok(())
}

/// Model `m`'s seed count and interval per horizon over the rows of one split.
fn model_intervals(
    cell: &[&Row],
    family: &str,
    split: &str,
    m: &str,
    horizons: &[usize],
) -> Result<ModelIntervals> {
    let mr: Vec<&Row> = cell.iter().copied().filter(|r| r.model == m).collect();
    let seeds = distinct(
        mr.iter()
            .map(|r| r.seed.to_string())
            .collect::<Vec<_>>()
            .iter()
            .map(String::as_str),
    )
    .len();
    let cis = horizons
        .iter()
        .map(|h| {
            let hr: Vec<&Row> = mr.iter().copied().filter(|r| r.horizon == *h).collect();
            error_interval(&hr, family, split, m, *h)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((m.to_string(), seeds, cis))
}

/// One line of a split's error table; the ratio is to the reference model's IQM (`–`
/// without a reference or when its IQM is not positive).
fn table_line(
    m: &str,
    seeds: usize,
    cis: &[ConfidenceInterval],
    reference: Option<&[ConfidenceInterval]>,
) -> Result<String> {
    let mut line = format!("| {m} | {seeds} |");
    for (i, ci) in cis.iter().enumerate() {
        let ratio = reference.map_or("–".to_string(), |r| {
            if r[i].point > 0.0 {
                format!("{:.3}", ci.point / r[i].point)
            } else {
                "–".into()
            }
        });
        write!(
            line,
            " {} [{}, {}] | {ratio} |",
            fmt(ci.point),
            fmt(ci.lo),
            fmt(ci.hi)
        )?;
    }
    Ok(line)
}

/// The rules of the sections below, stated once at the top of the report.
const RULES: &str = "\
Figures (`figures/*.svg`, each with a PNG beside it): one colour per model in every figure, \
references dashed; `sim-true`, `sim-nearest-train` and `sim-canonical` are not drawn (they score \
≈ 0 by construction on the variant itself, a training or the canonical morphology, which would \
collapse a log axis) but are in the tables.\n\n\
Error vs multiplier (figures `error_vs_multiplier_<family>_<quantity>.svg`): every variant of \
the splits trained on `train` (train, interpolation, extrapolation, composition) at its factor of \
the quantity (the override on a body group where the variant has one, else the family-wide \
multiplier, both from the `multiplier:*` / `override:*` rows), the error averaged over seeds; \
filled dots and the line are the one-factor variants (every other quantity canonical), open \
dots the others; shaded: the range of the quantity over the training morphologies. The heatmap \
(`error_heatmap_<family>.svg`) bins the test variants over the two quantities with the widest \
range, cells coloured by the geometric-mean error of `graphop` (or the first model) at the \
longest horizon, bins without a variant hatched grey (not evaluated), training morphologies as \
black dots, their range as a rectangle.\n\n\
Planning: `return` is the mean undiscounted episode return of a variant; per split and model \
the values of every variant and seed are summarized by the IQM with a 95 % stratified-bootstrap \
interval as above. `normalized` is `(R - R_random) / (R_oracle - R_random)` per variant and \
seed (`random`: uniform actions, `oracle`: MPPI through the simulator), on the variants where \
the oracle beats the random policy.\n\n\
Diagnostics (rows of split `diagnostic`, rule in `crates/graphop-bench/src/diagnostics.rs`): each model's \
run on `train` with the first seed; the base variant is the training morphology nearest the \
canonical one, the controlled variants change one quantity of it; the states are drawn from the \
base variant's dataset. Operator swap: cosine between the model's and the simulator's one-step \
change of the next observation (base to controlled variant, same state and action, \
std-normalized), over all states stacked (`median`: per-state median), and the ratio of their \
norms. Spectrum: energy shares of the local (same-body), graph-supported (parent-child) and \
residual blocks of the one-step increment Jacobian, the residual singular values over the \
Jacobian's Frobenius norm (mean over states; min-max bars) and the fraction of residual energy \
in the top r; `fd step change` and `fd asymmetry` (worst state) check the finite differences.\n";

/// The training split of the error-vs-multiplier figures and the splits trained on it.
const ON_TRAIN: [&str; 4] = ["train", "interpolation", "extrapolation", "composition"];

/// The model the heatmap shows when present.
const HEATMAP_MODEL: &str = "graphop";

/// Model names of the planning references (graphop-plan's random policy and oracle).
const RANDOM: &str = "random";
const ORACLE: &str = "oracle";

/// The morphology rows of every variant: `variant -> rows`, in first-appearance order.
fn morphologies<'a>(fam: &[&'a Row], diagnostic: bool) -> Vec<(String, Vec<&'a Row>)> {
    let rows: Vec<&Row> = fam
        .iter()
        .copied()
        .filter(|r| {
            r.model == NO_MODEL
                && (r.metric.starts_with(MULTIPLIER) || r.metric.starts_with(OVERRIDE))
                && (r.split == DIAGNOSTIC_SPLIT) == diagnostic
        })
        .collect();
    distinct(rows.iter().map(|r| r.variant.as_str()))
        .into_iter()
        .map(|v| {
            let mine = rows.iter().copied().filter(|r| r.variant == v).collect();
            (v, mine)
        })
        .collect()
}

/// Whether a variant's rows show every quantity but `q` canonical and no override.
fn one_factor(rows: &[&Row], q: Quantity) -> bool {
    rows.iter().all(|r| {
        if r.metric.starts_with(OVERRIDE) {
            return false;
        }
        r.metric == format!("{MULTIPLIER}{q}") || r.value == 1.0
    })
}

fn mean(v: &[f64]) -> Option<f64> {
    #[allow(clippy::cast_precision_loss)]
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Error-vs-multiplier figures (one per quantity) and the heatmap of one family.
fn multiplier_figures(md: &mut String, dir: &Path, family: &str, fam: &[&Row]) -> Result<()> {
    let Some(data) = MultiplierData::of(fam) else {
        return Ok(());
    };
    writeln!(md, "### {family}: error vs multiplier\n")?;
    for q in Quantity::ALL {
        let Some(envelope) = data.train_range(q) else {
            continue;
        };
        let name = format!("error_vs_multiplier_{family}_{q}.svg");
        figures::error_vs_multiplier(
            &dir.join(&name),
            &format!("{family}: error vs {q}"),
            q.name(),
            envelope,
            &data.panels(q),
        )?;
        writeln!(md, "![{family} error vs {q}](figures/{name})\n")?;
    }
    data.heatmap(md, dir, family)
}

/// What the multiplier figures of one family read: the morphologies with their multiplier
/// rows, the `nmse` rows of the splits the figures show, the horizons shown (the shortest
/// and the longest) and the models.
struct MultiplierData<'a> {
    morph: Vec<(String, Vec<&'a Row>)>,
    errors: Vec<&'a Row>,
    shown: Vec<usize>,
    models: Vec<String>,
}

impl<'a> MultiplierData<'a> {
    /// `None` when the family has no morphology rows or no error rows.
    fn of(fam: &[&'a Row]) -> Option<MultiplierData<'a>> {
        let morph = morphologies(fam, false);
        if morph.is_empty() {
            return None;
        }
        let errors: Vec<&Row> = fam
            .iter()
            .copied()
            .filter(|r| r.metric == "nmse" && ON_TRAIN.contains(&r.split.as_str()))
            .collect();
        let mut horizons: Vec<usize> = errors.iter().map(|r| r.horizon).collect();
        horizons.sort_unstable();
        horizons.dedup();
        let shown: Vec<usize> = match (horizons.first(), horizons.last()) {
            (Some(&a), Some(&b)) if a != b => vec![a, b],
            (Some(&a), _) => vec![a],
            _ => return None,
        };
        let models = distinct(errors.iter().map(|r| r.model.as_str()));
        Some(MultiplierData {
            morph,
            errors,
            shown,
            models,
        })
    }

    /// The split of variant `v`.
    fn split_of(&self, v: &str) -> Option<String> {
        self.errors
            .iter()
            .find(|r| r.variant == v)
            .map(|r| r.split.clone())
    }

    /// Model `m`'s mean error on variant `v` at horizon `h`.
    fn error(&self, v: &str, m: &str, h: usize) -> Option<f64> {
        let vals: Vec<f64> = self
            .errors
            .iter()
            .filter(|r| r.variant == v && r.model == m && r.horizon == h)
            .map(|r| r.value)
            .collect();
        mean(&vals)
    }

    /// The training variants' range of quantity `q`'s multiplier.
    fn train_range(&self, q: Quantity) -> Option<(f64, f64)> {
        let vals: Vec<f64> = self
            .morph
            .iter()
            .filter(|(v, _)| self.split_of(v).as_deref() == Some("train"))
            .filter_map(|(_, rows)| factor_of(rows, q))
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo.is_finite()).then_some((lo, hi))
    }

    /// One panel per shown horizon: every model's error against quantity `q`'s multiplier.
    fn panels(&self, q: Quantity) -> Vec<MultiplierPanel> {
        self.shown
            .iter()
            .map(|&h| MultiplierPanel {
                horizon: h,
                models: self
                    .models
                    .iter()
                    .map(|m| ModelPoints {
                        model: m.clone(),
                        points: self
                            .morph
                            .iter()
                            .filter_map(|(v, rows)| {
                                Some(VariantPoint {
                                    x: factor_of(rows, q)?,
                                    y: self.error(v, m, h)?,
                                    one_factor: one_factor(rows, q),
                                })
                            })
                            .collect(),
                    })
                    .collect(),
            })
            .collect()
    }

    /// The heatmap of the reference model's error at the longest shown horizon over the two
    /// quantities with the widest range among the test variants.
    fn heatmap(&self, md: &mut String, dir: &Path, family: &str) -> Result<()> {
        let tests: Vec<&(String, Vec<&Row>)> = self
            .morph
            .iter()
            .filter(|(v, _)| self.split_of(v).is_some_and(|s| s != "train"))
            .collect();
        let range = |q: Quantity| {
            let vals: Vec<f64> = tests.iter().filter_map(|(_, r)| factor_of(r, q)).collect();
            vals.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - vals.iter().copied().fold(f64::INFINITY, f64::min)
        };
        let mut by_range: Vec<Quantity> = Quantity::ALL.to_vec();
        by_range.sort_by(|a, b| range(*b).total_cmp(&range(*a)));
        let (qx, qy) = (by_range[0], by_range[1]);
        let model = if self.models.iter().any(|m| m == HEATMAP_MODEL) {
            HEATMAP_MODEL.to_string()
        } else {
            self.models[0].clone()
        };
        let Some(&h) = self.shown.last() else {
            return Ok(());
        };
        let points: Vec<(f64, f64, f64)> = tests
            .iter()
            .filter_map(|(v, r)| {
                Some((
                    factor_of(r, qx)?,
                    factor_of(r, qy)?,
                    self.error(v, &model, h)?,
                ))
            })
            .collect();
        let train: Vec<(f64, f64)> = self
            .morph
            .iter()
            .filter(|(v, _)| self.split_of(v).as_deref() == Some("train"))
            .filter_map(|(_, r)| Some((factor_of(r, qx)?, factor_of(r, qy)?)))
            .collect();
        let (Some(ex), Some(ey)) = (self.train_range(qx), self.train_range(qy)) else {
            return Ok(());
        };
        if points.is_empty() {
            return Ok(());
        }
        let name = format!("error_heatmap_{family}.svg");
        figures::error_heatmap(
            &dir.join(&name),
            &format!("{family}: {model} error at H = {h}"),
            (qx.name(), qy.name()),
            &points,
            &train,
            (ex, ey),
        )?;
        writeln!(md, "![{family} error heatmap](figures/{name})\n")?;
        Ok(())
    }
}

/// The planning table of one family, when it has `return` rows.
fn planning(md: &mut String, family: &str, fam: &[&Row]) -> Result<()> {
    let returns: Vec<&Row> = fam
        .iter()
        .copied()
        .filter(|r| r.metric == "return")
        .collect();
    writeln!(md, "### {family}: planning returns\n")?;
    if returns.is_empty() {
        writeln!(
            md,
            "No `return` rows in metrics.csv (planning not evaluated).\n"
        )?;
        return Ok(());
    }
    writeln!(
        md,
        "| split | model | variants | seeds | return IQM [95 % CI] | normalized IQM [95 % CI] | normalized on |\n|---|---|---|---|---|---|---|"
    )?;
    let given: Vec<&Row> = fam
        .iter()
        .copied()
        .filter(|r| r.metric == "return_normalized")
        .collect();
    for split in split_order(distinct(returns.iter().map(|r| r.split.as_str()))) {
        let cell: Vec<&Row> = returns
            .iter()
            .copied()
            .filter(|r| r.split == split)
            .collect();
        for m in distinct(cell.iter().map(|r| r.model.as_str())) {
            let line = planning_row(family, &split, &m, &cell, &given)?;
            writeln!(md, "{line}")?;
        }
    }
    writeln!(md)?;
    Ok(())
}

/// Model `m`'s line of the planning table on one split: variants, seeds, the return's IQM
/// and interval, and the normalized return's (from `given` rows, else against the split's
/// random and oracle rows per variant).
fn planning_row(
    family: &str,
    split: &str,
    m: &str,
    cell: &[&Row],
    given: &[&Row],
) -> Result<String> {
    let reference = |model: &str, variant: &str| {
        let v: Vec<f64> = cell
            .iter()
            .filter(|r| r.model == model && r.variant == variant)
            .map(|r| r.value)
            .collect();
        mean(&v)
    };
    let mr: Vec<&Row> = cell.iter().copied().filter(|r| r.model == m).collect();
    let variants = distinct(mr.iter().map(|r| r.variant.as_str())).len();
    let seeds = distinct(
        mr.iter()
            .map(|r| r.seed.to_string())
            .collect::<Vec<_>>()
            .iter()
            .map(String::as_str),
    )
    .len();
    let ci = aggregate(&mr, &format!("{family}/{split}/{m}/return"))?;
    let normalized: Vec<Row> = if given.is_empty() {
        mr.iter()
            .filter_map(|r| {
                let (lo, hi) = (
                    reference(RANDOM, &r.variant)?,
                    reference(ORACLE, &r.variant)?,
                );
                (hi > lo).then(|| Row {
                    value: (r.value - lo) / (hi - lo),
                    ..(*r).clone()
                })
            })
            .collect()
    } else {
        given
            .iter()
            .filter(|r| r.split == split && r.model == m)
            .map(|r| (*r).clone())
            .collect()
    };
    let nrefs: Vec<&Row> = normalized.iter().collect();
    let (ncell, on) = if nrefs.is_empty() || m == RANDOM || m == ORACLE {
        ("–".to_string(), "–".to_string())
    } else {
        let n = aggregate(&nrefs, &format!("{family}/{split}/{m}/return_normalized"))?;
        let on = distinct(nrefs.iter().map(|r| r.variant.as_str())).len();
        (
            format!("{} [{}, {}]", fmt(n.point), fmt(n.lo), fmt(n.hi)),
            format!("{on} variants"),
        )
    };
    Ok(format!(
        "| {split} | {m} | {variants} | {seeds} | {} [{}, {}] | {ncell} | {on} |",
        fmt(ci.point),
        fmt(ci.lo),
        fmt(ci.hi)
    ))
}

/// A controlled diagnostic variant: its id, the quantity it changes and its value.
type ControlledVariant = (String, Quantity, f64);

/// The diagnostic variants: the base (no operator-swap rows) and the controlled variants.
fn controlled(fam: &[&Row]) -> Option<(String, Vec<ControlledVariant>)> {
    let morph = morphologies(fam, true);
    let has_swap = |v: &str| {
        fam.iter().any(|r| {
            r.split == DIAGNOSTIC_SPLIT && r.variant == v && r.metric.starts_with("opswap:")
        })
    };
    let (base, base_rows) = morph.iter().find(|(v, _)| !has_swap(v))?;
    let mut out = Vec::new();
    for (v, rows) in morph.iter().filter(|(v, _)| has_swap(v)) {
        let changed = Quantity::ALL
            .into_iter()
            .find(|&q| factor_of(rows, q) != factor_of(base_rows, q));
        if let (Some(q), Some(x)) = (changed, changed.and_then(|q| factor_of(rows, q))) {
            out.push((v.clone(), q, x));
        }
    }
    Some((base.clone(), out))
}

fn diag_value(fam: &[&Row], variant: &str, model: &str, metric: &str) -> Option<f64> {
    fam.iter()
        .find(|r| {
            r.split == DIAGNOSTIC_SPLIT
                && r.variant == variant
                && r.model == model
                && r.metric == metric
        })
        .map(|r| r.value)
}

fn or_dash(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_string(), fmt)
}

/// The operator-swap table and figure of one family.
fn operator_swap(md: &mut String, dir: &Path, family: &str, fam: &[&Row]) -> Result<()> {
    let Some((_, variants)) = controlled(fam) else {
        return Ok(());
    };
    if variants.is_empty() {
        return Ok(());
    }
    let models = distinct(
        fam.iter()
            .filter(|r| r.split == DIAGNOSTIC_SPLIT && r.metric == "opswap:magnitude_ratio")
            .map(|r| r.model.as_str()),
    );
    writeln!(md, "### {family}: operator swap\n")?;
    let mut sorted = variants.clone();
    sorted.sort_by(|a, b| {
        (a.1, a.2)
            .partial_cmp(&(b.1, b.2))
            .expect("finite multipliers")
    });
    swap_table(md, fam, &models, &sorted)?;
    let curves = swap_curves(fam, &models, &sorted);
    let name = format!("operator_swap_{family}.svg");
    figures::operator_swap(
        &dir.join(&name),
        &format!("{family}: operator swap"),
        &curves,
    )?;
    writeln!(md, "\n![{family} operator swap](figures/{name})\n")?;
    Ok(())
}

/// The operator-swap table: per controlled variant, the simulator's change and each model's
/// cosine (median) and magnitude ratio; then each model's mean cosine.
fn swap_table(
    md: &mut String,
    fam: &[&Row],
    models: &[String],
    sorted: &[ControlledVariant],
) -> Result<()> {
    let mut header = String::from("| quantity | multiplier | simulator change (RMS) |");
    let mut rule = String::from("|---|---|---|");
    for m in models {
        write!(header, " {m} cosine (median) | {m} ratio |")?;
        rule.push_str("---|---|");
    }
    writeln!(md, "{header}\n{rule}")?;
    for (v, q, x) in sorted {
        let mut line = format!(
            "| {q} | {x} | {} |",
            or_dash(diag_value(fam, v, SIMULATOR, "opswap:sim_change"))
        );
        for m in models {
            write!(
                line,
                " {} ({}) | {} |",
                or_dash(diag_value(fam, v, m, "opswap:cosine")),
                or_dash(diag_value(fam, v, m, "opswap:cosine_median")),
                or_dash(diag_value(fam, v, m, "opswap:magnitude_ratio"))
            )?;
        }
        writeln!(md, "{line}")?;
    }
    for m in models {
        let cos: Vec<f64> = sorted
            .iter()
            .filter_map(|(v, _, _)| diag_value(fam, v, m, "opswap:cosine"))
            .collect();
        if let Some(c) = mean(&cos) {
            writeln!(
                md,
                "\n`{m}`: mean cosine over the {} controlled variants {}.",
                cos.len(),
                fmt(c)
            )?;
        }
    }
    Ok(())
}

/// Per model, one curve per quantity of (multiplier, cosine, magnitude ratio) points.
fn swap_curves(
    fam: &[&Row],
    models: &[String],
    sorted: &[ControlledVariant],
) -> Vec<(String, Vec<SwapCurve>)> {
    models
        .iter()
        .map(|m| {
            let per_q = Quantity::ALL
                .iter()
                .map(|&q| SwapCurve {
                    quantity: q.to_string(),
                    points: sorted
                        .iter()
                        .filter(|(_, vq, _)| *vq == q)
                        .filter_map(|(v, _, x)| {
                            Some((
                                *x,
                                diag_value(fam, v, m, "opswap:cosine")?,
                                diag_value(fam, v, m, "opswap:magnitude_ratio")?,
                            ))
                        })
                        .collect(),
                })
                .filter(|c| !c.points.is_empty())
                .collect();
            (m.clone(), per_q)
        })
        .collect()
}

/// The transition-Jacobian spectrum table and figure of one family.
fn spectrum(md: &mut String, dir: &Path, family: &str, fam: &[&Row]) -> Result<()> {
    let rows: Vec<&Row> = fam
        .iter()
        .copied()
        .filter(|r| r.split == DIAGNOSTIC_SPLIT && r.metric.starts_with("spectrum:"))
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    let mut names = distinct(rows.iter().map(|r| r.model.as_str()));
    names.sort_by_key(|m| m != SIMULATOR);
    let get = |m: &str, metric: &str, h: Option<usize>| {
        rows.iter()
            .find(|r| r.model == m && r.metric == metric && h.is_none_or(|h| r.horizon == h))
            .map(|r| (r.horizon, r.value))
    };
    writeln!(md, "### {family}: transition-Jacobian spectrum\n")?;
    writeln!(
        md,
        "| Jacobian | states | local | graph | residual | top-r energy (r) | σ1 | σ2 | σ3 | σ4 | fd step change | fd asymmetry |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    let mut curves = Vec::new();
    let mut rank = 0;
    for m in &names {
        let v = |metric: &str| or_dash(get(m, metric, None).map(|x| x.1));
        let topr = get(m, "spectrum:topr_energy", None);
        if m == SIMULATOR {
            rank = topr.map_or(0, |t| t.0);
        }
        let sv = |k: usize| or_dash(get(m, "spectrum:sv", Some(k)).map(|x| x.1));
        writeln!(
            md,
            "| {m} | {} | {} | {} | {} | {} ({}) | {} | {} | {} | {} | {} | {} |",
            get(m, "spectrum:states", None).map_or_else(|| "–".into(), |x| x.1.to_string()),
            v("spectrum:local_share"),
            v("spectrum:graph_share"),
            v("spectrum:residual_share"),
            or_dash(topr.map(|t| t.1)),
            topr.map_or(0, |t| t.0),
            sv(1),
            sv(2),
            sv(3),
            sv(4),
            v("spectrum:fd_step_change"),
            v("spectrum:fd_asymmetry"),
        )?;
        let points: Vec<(usize, f64, f64, f64)> = rows
            .iter()
            .filter(|r| r.model == *m && r.metric == "spectrum:sv")
            .filter_map(|r| {
                Some((
                    r.horizon,
                    r.value,
                    get(m, "spectrum:sv_min", Some(r.horizon))?.1,
                    get(m, "spectrum:sv_max", Some(r.horizon))?.1,
                ))
            })
            .collect();
        curves.push(SpectrumCurve {
            name: m.clone(),
            points,
        });
    }
    let name = format!("spectrum_{family}.svg");
    figures::spectrum(
        &dir.join(&name),
        &format!("{family}: residual spectrum of the increment Jacobian"),
        &curves,
        rank,
    )?;
    writeln!(md, "\n![{family} spectrum](figures/{name})\n")?;
    Ok(())
}
