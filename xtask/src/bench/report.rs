//! `report.md` and `figures/*.svg` from the rows of `metrics.csv` alone.
//!
//! Aggregation rule (the rliable convention): for each family, split, model and horizon, the
//! values of every variant (morphology) and training seed are pooled and summarized by the
//! interquartile mean; its 95 % confidence interval is a percentile stratified bootstrap with
//! the variants as strata and the seeds resampled within each variant.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use graphop_splits::{ConfidenceInterval, Split, iqm_with_ci, write_atomic};

use super::csv::Row;
use super::figures::{self, Curve};
use super::pipeline::derive_seed;

/// Bootstrap replicates of every interval.
pub const REPLICATES: usize = 2000;

/// The model every ratio is taken against, when present.
pub const REFERENCE_MODEL: &str = "mlp-context";

/// Distinct values in first-appearance order.
fn distinct<'a>(rows: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in rows {
        if !out.iter().any(|o| o == r) {
            out.push(r.to_string());
        }
    }
    out
}

/// Splits in the benchmark's order, then any unknown names.
fn split_order(names: Vec<String>) -> Vec<String> {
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
fn aggregate(rows: &[&Row], label: &str) -> Result<ConfidenceInterval> {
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

fn fmt(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e4) {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

/// Writes `dir/report.md` and `dir/figures/*.svg` from `rows`.
pub fn write(dir: &Path, rows: &[Row]) -> Result<()> {
    let figures_dir = dir.join("figures");
    std::fs::create_dir_all(&figures_dir)?;
    let mut md = String::new();
    writeln!(md, "# Benchmark report: `{}`\n", dir.display())?;
    writeln!(
        md,
        "Metric `nmse`: open-loop H-step prediction error in the gymnasium observation layout \
         (qpos without x, qvel), each dimension divided by its training-split std, squared and \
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
    writeln!(
        md,
        "Planning returns: not evaluated by this runner yet (no planning rows in metrics.csv).\n"
    )?;
    writeln!(
        md,
        "Diagnostics (operator swap, transition-Jacobian spectrum): not computed by this runner yet.\n"
    )?;
    for family in distinct(rows.iter().map(|r| r.family.as_str())) {
        writeln!(md, "## {family}\n")?;
        let fam: Vec<&Row> = rows.iter().filter(|r| r.family == family).collect();
        for split in split_order(distinct(fam.iter().map(|r| r.split.as_str()))) {
            let cell: Vec<&Row> = fam
                .iter()
                .copied()
                .filter(|r| r.split == split && r.metric == "nmse")
                .collect();
            let models = distinct(cell.iter().map(|r| r.model.as_str()));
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
            let mut table: Vec<(String, usize, Vec<ConfidenceInterval>)> = Vec::new();
            for m in &models {
                let mr: Vec<&Row> = cell.iter().copied().filter(|r| &r.model == m).collect();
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
                        let hr: Vec<&Row> =
                            mr.iter().copied().filter(|r| r.horizon == *h).collect();
                        aggregate(&hr, &format!("{family}/{split}/{m}/{h}"))
                    })
                    .collect::<Result<Vec<_>>>()?;
                table.push((m.clone(), seeds, cis));
            }
            let reference = table
                .iter()
                .find(|(m, _, _)| m == REFERENCE_MODEL)
                .map(|(_, _, c)| c.clone());
            for (m, seeds, cis) in &table {
                let mut line = format!("| {m} | {seeds} |");
                for (i, ci) in cis.iter().enumerate() {
                    let ratio = reference.as_ref().map_or("–".to_string(), |r| {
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
                writeln!(md, "{line}")?;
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
        }
    }
    write_atomic(&dir.join("report.md"), md.as_bytes())
        .with_context(|| format!("writing {}", dir.join("report.md").display()))?;
    Ok(())
}
