//! The report's first section: does the benchmark see morphology at this budget?
//!
//! Per family: what the data are (share of healthy states, mean forward velocity of the
//! root, per split), then one table at the headline horizon with every model beside the
//! morphology-blind floor (`sim-blind`, [`crate::references`]): its IQM and 95 % interval,
//! its ratio to the floor, whether it beats the floor (the interval's upper end below the
//! floor), and the seed-to-seed spread (the range of the per-seed IQMs). The verdict reads
//! the extrapolation split: the family is *morphology-limited* when the best learned model
//! reaches the blind floor there, i.e. only knowing morphology can lower the error further;
//! otherwise it is *learning-limited* and the ranking says more about fitting than about
//! generalizing across morphologies.

use std::fmt::Write as _;
use std::path::Path;

use graphop_splits::{ConfidenceInterval, iqm};

use crate::csv::{NO_MODEL, Row};
use crate::curve::step_of;
use crate::error::Result;
use crate::figures::{self, Curve};
use crate::pipeline::NO_CHANGE;
use crate::references::{SIM_BLIND, SIM_CANONICAL, SIM_NEAREST, SIM_TRUE};
use crate::report::{aggregate, distinct, fmt, split_order};

/// The horizon of the headline table.
pub const HEADLINE_HORIZON: usize = 10;
/// Dataset statistic: the share of recorded states that are healthy.
pub const HEALTHY_SHARE: &str = "healthy_share";
/// Dataset statistic: the mean forward (root x) velocity over recorded states.
pub const FORWARD_VELOCITY: &str = "forward_velocity";

/// Whether a model name is one of the references rather than a learned model.
pub fn is_reference(model: &str) -> bool {
    [NO_CHANGE, SIM_TRUE, SIM_BLIND, SIM_NEAREST, SIM_CANONICAL].contains(&model)
}

/// One family's headline lines: every split with nmse rows, in the benchmark's order, and
/// the line of every model and reference evaluated on it at [`HEADLINE_HORIZON`].
pub struct FamilyHeadline {
    family: String,
    per_split: Vec<(String, Vec<Line>)>,
}

/// The headline lines of every family of `rows`, computed once for the summary figures and
/// the headline tables.
pub fn compute(rows: &[Row]) -> Result<Vec<FamilyHeadline>> {
    distinct(rows.iter().map(|r| r.family.as_str()))
        .into_iter()
        .map(|family| {
            let fam: Vec<&Row> = rows.iter().filter(|r| r.family == family).collect();
            let splits = split_order(distinct(
                fam.iter()
                    .filter(|r| r.metric == "nmse")
                    .map(|r| r.split.as_str()),
            ));
            let per_split = splits
                .into_iter()
                .map(|split| {
                    let lines = lines(&family, &split, &cell(&fam, &split))?;
                    Ok((split, lines))
                })
                .collect::<Result<_>>()?;
            Ok(FamilyHeadline { family, per_split })
        })
        .collect()
}

/// The references of the summary figures, with their legend labels.
const SUMMARY_REFERENCES: [(&str, &str); 2] = [
    (SIM_BLIND, "sim-blind (blind floor)"),
    (NO_CHANGE, "no-change"),
];

/// Appends the summary section (one figure per family, written into `figures_dir`).
pub fn summary(md: &mut String, figures_dir: &Path, headlines: &[FamilyHeadline]) -> Result<()> {
    if headlines.is_empty() {
        return Ok(());
    }
    writeln!(md, "## Summary\n")?;
    writeln!(
        md,
        "Per family and split: each learned model's open-loop error at H = {HEADLINE_HORIZON} \
         (normalized MSE, IQM over variants × seeds, dot) with its 95 % interval (bars), beside \
         the morphology-blind floor `{SIM_BLIND}` (solid black) and `{NO_CHANGE}` (dashed grey). \
         A model below the floor uses morphology.\n"
    )?;
    for h in headlines {
        let splits: Vec<String> = h.per_split.iter().map(|(s, _)| s.clone()).collect();
        let mut names: Vec<String> = Vec::new();
        for (_, lines) in &h.per_split {
            for l in lines.iter().filter(|l| !is_reference(&l.model)) {
                if !names.contains(&l.model) {
                    names.push(l.model.clone());
                }
            }
        }
        let labelled = names
            .iter()
            .map(|n| (n.as_str(), n.as_str()))
            .chain(SUMMARY_REFERENCES);
        let models: Vec<figures::SummaryModel> = labelled
            .map(|(model, label)| figures::SummaryModel {
                model: model.to_string(),
                label: label.to_string(),
                per_split: h
                    .per_split
                    .iter()
                    .map(|(_, lines)| {
                        lines
                            .iter()
                            .find(|l| l.model == model)
                            .map(|l| ConfidenceInterval {
                                point: l.point,
                                lo: l.lo,
                                hi: l.hi,
                                level: 0.95,
                            })
                    })
                    .collect(),
            })
            .filter(|m| m.per_split.iter().any(Option::is_some))
            .collect();
        let name = format!("summary_{}.svg", h.family);
        figures::summary(
            &figures_dir.join(&name),
            &format!("{}: error at H = {HEADLINE_HORIZON} per split", h.family),
            "normalized H-step MSE (IQM)",
            &splits,
            &models,
        )?;
        writeln!(md, "![{} summary](figures/{name})\n", h.family)?;
    }
    Ok(())
}

/// Appends the headline section of every family to `md` (learning-curve figures into
/// `figures_dir`) from the lines of [`compute`].
pub fn write(
    md: &mut String,
    figures_dir: &Path,
    rows: &[Row],
    headlines: &[FamilyHeadline],
) -> Result<()> {
    writeln!(md, "## Headline: is the benchmark limited by morphology?\n")?;
    writeln!(
        md,
        "At H = {HEADLINE_HORIZON}, beside the morphology-blind floor `{SIM_BLIND}` (the mean of the \
         training morphologies' simulators from the aligned start: the best any predictor can do \
         that ignores morphology). `beats floor`: the 95 % interval lies below the floor. \
         `seed spread`: range of the per-seed IQMs. A family is morphology-limited when the best \
         learned model reaches the floor on extrapolation.\n"
    )?;
    for h in headlines {
        let family = &h.family;
        let fam: Vec<&Row> = rows.iter().filter(|r| &r.family == family).collect();
        writeln!(md, "### {family}\n")?;
        data_line(md, &fam)?;
        table(md, &h.per_split)?;
        let extrapolation = h
            .per_split
            .iter()
            .find(|(s, _)| s == "extrapolation")
            .map_or(&[][..], |(_, l)| l.as_slice());
        verdict(md, family, extrapolation)?;
        let floor = extrapolation
            .iter()
            .find(|l| l.model == SIM_BLIND)
            .map(|l| l.point);
        learning_curves(md, figures_dir, family, &fam, floor)?;
    }
    Ok(())
}

/// The extrapolation learning curve of every learned model beside the blind floor, and what
/// budget the best model's last measured rate would need to reach the floor.
fn learning_curves(
    md: &mut String,
    figures_dir: &Path,
    family: &str,
    fam: &[&Row],
    floor: Option<f64>,
) -> Result<()> {
    let split = "extrapolation";
    let rows: Vec<&Row> = fam
        .iter()
        .copied()
        .filter(|r| r.split == split && step_of(r).is_some())
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    let mut curves = Vec::new();
    for model in distinct(rows.iter().map(|r| r.model.as_str())) {
        let mr: Vec<&Row> = rows.iter().copied().filter(|r| r.model == model).collect();
        let mut steps: Vec<u64> = mr.iter().filter_map(|r| step_of(r)).collect();
        steps.sort_unstable();
        steps.dedup();
        let mut points = Vec::new();
        for s in steps {
            let at: Vec<&Row> = mr
                .iter()
                .copied()
                .filter(|r| step_of(r) == Some(s))
                .collect();
            points.push((
                s as usize,
                aggregate(&at, &format!("curve/{family}/{model}/{s}"))?,
            ));
        }
        curves.push(Curve { model, points });
    }
    if let Some(f) = floor {
        let xs: Vec<usize> = curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.0))
            .collect();
        let ci = ConfidenceInterval {
            point: f,
            lo: f,
            hi: f,
            level: 0.95,
        };
        let (a, b) = (
            xs.iter().copied().min().unwrap_or(1),
            xs.iter().copied().max().unwrap_or(1),
        );
        curves.push(Curve {
            model: SIM_BLIND.into(),
            points: vec![(a, ci), (b, ci)],
        });
    }
    let name = format!("learning_curve_{family}.svg");
    figures::error_curves(
        &figures_dir.join(&name),
        &format!("{family} / {split}: held-out error at H = {HEADLINE_HORIZON} while training"),
        "training step",
        &curves,
    )?;
    writeln!(md, "![{family} learning curves](figures/{name})\n")?;
    if let Some(f) = floor {
        budget_line(md, &curves, f)?;
    }
    Ok(())
}

/// The budget at which the best learned model's recent power-law rate reaches the floor
/// (`e ∝ steps^b` fitted to the last half of its curve, see [`tail_slope`]).
fn budget_line(md: &mut String, curves: &[Curve], floor: f64) -> Result<()> {
    let best = curves
        .iter()
        .filter(|c| c.model != SIM_BLIND && c.points.len() >= 2)
        .min_by(|a, b| {
            let last = |c: &Curve| c.points.last().map_or(f64::INFINITY, |p| p.1.point);
            last(a).total_cmp(&last(b))
        });
    let Some(c) = best else { return Ok(()) };
    let points: Vec<(f64, f64)> = c.points.iter().map(|p| (p.0 as f64, p.1.point)).collect();
    let (slope, k) = tail_slope(&points);
    let ((s1, e1), (s2, e2)) = (points[points.len() - k], points[points.len() - 1]);
    let over = if k == 2 {
        "its last two points".to_string()
    } else {
        format!("its last {k} checkpoints, fitted in log–log")
    };
    let (model, first, last, f) = (&c.model, fmt(e1), fmt(e2), fmt(floor));
    let line = match budget_verdict(s2, e2, slope, floor) {
        Budget::AtFloor => format!("The best model (`{model}`) is at the floor by step {s2}."),
        Budget::Reachable(needed) => format!(
            "Budget: the best model (`{model}`) errs {last} at step {s2} and its error falls as \
             steps^{slope:.2} over {over}; at that rate it would reach the floor ({f}) at \
             ≈ {needed:.1e} steps ({:.0}× this budget).",
            needed / s2
        ),
        Budget::OutOfReach => format!(
            "Budget: the best model's (`{model}`) held-out error falls as steps^{slope:.2} over \
             {over} ({first} at step {s1} → {last}); at that rate more than \
             {MAX_BUDGET_FACTOR}× this budget would not reach the floor ({f}): more steps \
             alone are not the way there."
        ),
        Budget::Stalled => format!(
            "Budget: the best model's (`{model}`) held-out error no longer falls over {over} \
             ({first} at step {s1} → {last}): more steps alone would not reach the floor ({f})."
        ),
    };
    writeln!(md, "{line}\n")?;
    Ok(())
}

/// The slope `b` of `ln e = a + b·ln s` over the last half of a learning curve's
/// `(steps, error)` points (at least two; least squares), and how many points it used. Two
/// points give the rate between them; more average out the checkpoint-to-checkpoint noise
/// that makes a two-point rate of a flat curve swing either way.
fn tail_slope(points: &[(f64, f64)]) -> (f64, usize) {
    let k = (points.len() / 2).max(2).min(points.len());
    let logs: Vec<(f64, f64)> = points[points.len() - k..]
        .iter()
        .map(|&(s, e)| (s.ln(), e.ln()))
        .collect();
    let n = k as f64;
    let (mx, my) = (
        logs.iter().map(|p| p.0).sum::<f64>() / n,
        logs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    (sxy / sxx, k)
}

/// The largest multiple of the run's budget the report extrapolates a learning curve to.
const MAX_BUDGET_FACTOR: f64 = 1000.0;

/// What a learning curve's last power-law rate says of reaching the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Budget {
    /// The last error is at or below the floor.
    AtFloor,
    /// The floor is reached at this many steps, within [`MAX_BUDGET_FACTOR`]× the budget.
    Reachable(f64),
    /// The error falls, too slowly to reach the floor within [`MAX_BUDGET_FACTOR`]×.
    OutOfReach,
    /// The error does not fall.
    Stalled,
}

/// The verdict for a curve at `steps` with error `error`, falling as `steps^slope`:
/// the floor is reached at `steps · (floor / error)^(1 / slope)`.
fn budget_verdict(steps: f64, error: f64, slope: f64, floor: f64) -> Budget {
    if error <= floor {
        return Budget::AtFloor;
    }
    if !(slope < 0.0 && slope.is_finite()) {
        return Budget::Stalled;
    }
    let needed = steps * (floor / error).powf(1.0 / slope);
    if needed <= MAX_BUDGET_FACTOR * steps {
        Budget::Reachable(needed)
    } else {
        Budget::OutOfReach
    }
}

/// The healthy share and forward velocity of the family's datasets, per split.
fn data_line(md: &mut String, fam: &[&Row]) -> Result<()> {
    let stat = |split: &str, metric: &str| -> Option<f64> {
        let v: Vec<f64> = fam
            .iter()
            .filter(|r| r.model == NO_MODEL && r.metric == metric && r.split == split)
            .map(|r| r.value)
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let splits = split_order(distinct(
        fam.iter()
            .filter(|r| r.metric == HEALTHY_SHARE)
            .map(|r| r.split.as_str()),
    ));
    if splits.is_empty() {
        return Ok(());
    }
    let parts: Vec<String> = splits
        .iter()
        .filter_map(|s| {
            let (h, v) = (stat(s, HEALTHY_SHARE)?, stat(s, FORWARD_VELOCITY)?);
            Some(format!("{s} {:.0} % healthy, {v:.2} m/s", 100.0 * h))
        })
        .collect();
    writeln!(md, "Data (mean over variants): {}.\n", parts.join("; "))?;
    Ok(())
}

/// One row of the headline table.
struct Line {
    model: String,
    point: f64,
    lo: f64,
    hi: f64,
    spread: Option<(f64, f64)>,
}

fn lines(family: &str, split: &str, cell: &[&Row]) -> Result<Vec<Line>> {
    let mut out = Vec::new();
    for model in distinct(cell.iter().map(|r| r.model.as_str())) {
        let mr: Vec<&Row> = cell.iter().copied().filter(|r| r.model == model).collect();
        let ci = aggregate(&mr, &format!("headline/{family}/{split}/{model}"))?;
        let mut seeds: Vec<u64> = mr.iter().map(|r| r.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        let per_seed: Vec<f64> = seeds
            .iter()
            .map(|&s| {
                let v: Vec<f64> = mr.iter().filter(|r| r.seed == s).map(|r| r.value).collect();
                iqm(&v)
            })
            .collect::<Result<_, _>>()?;
        let spread = (per_seed.len() > 1).then(|| {
            let lo = per_seed.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = per_seed.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (lo, hi)
        });
        out.push(Line {
            model,
            point: ci.point,
            lo: ci.lo,
            hi: ci.hi,
            spread,
        });
    }
    Ok(out)
}

fn cell<'a>(fam: &[&'a Row], split: &str) -> Vec<&'a Row> {
    fam.iter()
        .copied()
        .filter(|r| r.split == split && r.metric == "nmse" && r.horizon == HEADLINE_HORIZON)
        .collect()
}

fn table(md: &mut String, per_split: &[(String, Vec<Line>)]) -> Result<()> {
    writeln!(
        md,
        "| split | model | H={HEADLINE_HORIZON} IQM [95 % CI] | × floor | beats floor | seed spread |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|")?;
    for (split, lines) in per_split {
        let floor = lines.iter().find(|l| l.model == SIM_BLIND).map(|l| l.point);
        for l in lines {
            let ratio = floor
                .filter(|f| *f > 0.0)
                .map_or("–".into(), |f| format!("{:.1}", l.point / f));
            let beats = match floor {
                Some(f) if !is_reference(&l.model) => {
                    if l.hi < f {
                        "yes"
                    } else {
                        "no"
                    }
                }
                _ => "–",
            };
            let spread = l
                .spread
                .map_or("–".into(), |(a, b)| format!("{}–{}", fmt(a), fmt(b)));
            writeln!(
                md,
                "| {split} | {} | {} [{}, {}] | {ratio} | {beats} | {spread} |",
                l.model,
                fmt(l.point),
                fmt(l.lo),
                fmt(l.hi)
            )?;
        }
    }
    writeln!(md)?;
    Ok(())
}

/// The family's verdict from its extrapolation lines at the headline horizon.
fn verdict(md: &mut String, family: &str, lines: &[Line]) -> Result<()> {
    let floor = lines.iter().find(|l| l.model == SIM_BLIND);
    let best = lines
        .iter()
        .filter(|l| !is_reference(&l.model))
        .min_by(|a, b| a.point.total_cmp(&b.point));
    match (floor, best) {
        (Some(f), Some(b)) if b.point <= f.point => writeln!(
            md,
            "**{family}: morphology-limited.** On extrapolation at H = {HEADLINE_HORIZON} the best \
             learned model (`{}`, {}) reaches the blind floor ({}).\n",
            b.model,
            fmt(b.point),
            fmt(f.point)
        )?,
        (Some(f), Some(b)) => writeln!(
            md,
            "**{family}: learning-limited.** On extrapolation at H = {HEADLINE_HORIZON} the best \
             learned model (`{}`, {}) errs {:.1}× the blind floor ({}): at this budget the \
             ranking measures fitting more than the use of morphology.\n",
            b.model,
            fmt(b.point),
            b.point / f.point,
            fmt(f.point)
        )?,
        _ => writeln!(
            md,
            "No extrapolation rows at H = {HEADLINE_HORIZON}: no verdict.\n"
        )?,
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tail_slope_is_the_two_point_rate_or_a_fit_over_the_last_half() {
        let (b, k) = tail_slope(&[(1000.0, 0.4), (2000.0, 0.2)]);
        assert_eq!(k, 2);
        assert!((b + 1.0).abs() < 1e-12, "{b}");
        // A power law e = 3·s^-0.5 over ten checkpoints: the last five recover it exactly.
        let law: Vec<(f64, f64)> = (1..=10)
            .map(|i| (1000.0 * i as f64, 3.0 * (1000.0 * i as f64).powf(-0.5)))
            .collect();
        let (b, k) = tail_slope(&law);
        assert_eq!(k, 5);
        assert!((b + 0.5).abs() < 1e-9, "{b}");
        // A flat curve with a last dip: the two-point rate is steep, the fit is not.
        let mut flat: Vec<(f64, f64)> = (1..=10).map(|i| (1000.0 * i as f64, 0.17)).collect();
        flat[8].1 = 0.18;
        flat[9].1 = 0.165;
        let two = (0.165f64 / 0.18).ln() / (10.0f64 / 9.0).ln();
        let (b, _) = tail_slope(&flat);
        assert!(two < -0.8 && b > -0.2, "two-point {two}, fitted {b}");
    }

    #[test]
    fn budget_verdict_extrapolates_only_within_a_thousand_budgets() {
        assert_eq!(budget_verdict(2000.0, 0.01, -0.5, 0.02), Budget::AtFloor);
        // Error 0.4 falling as steps^-0.5: 4x the steps halve it, so 0.1 needs 16x.
        let Budget::Reachable(n) = budget_verdict(2000.0, 0.4, -0.5, 0.1) else {
            panic!("reachable")
        };
        assert!((n - 32_000.0).abs() < 1e-6, "{n}");
        // The standard profile's Hopper curve: steps^-0.02 from 0.19 to 0.01 is 1e59 budgets.
        assert_eq!(
            budget_verdict(2000.0, 0.1931, -0.02, 0.0101),
            Budget::OutOfReach
        );
        assert_eq!(budget_verdict(2000.0, 0.48, 0.03, 0.05), Budget::Stalled);
        assert_eq!(
            budget_verdict(2000.0, 0.48, f64::NAN, 0.05),
            Budget::Stalled
        );
    }
}
