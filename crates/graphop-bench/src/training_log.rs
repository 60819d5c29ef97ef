//! What the trainer's log says about a run: the structured operator's diagnostics and each
//! loss term's share of the objective, summarized into result rows and a report table.
//!
//! graphop-wm's trainer writes one `losses.csv` line per step: every term of Eq. (total_loss)
//! and, for GraphOp-WM, the operator at the first rollout step (`1 + d` mean and spread over
//! nodes, `‖A B̄‖ / ‖ΔZ‖`, `‖A B̄‖ / ‖B̄‖`, and the gates' mean openness `|tanh g|`). The rows
//! here average the last tenth of the steps (at least one), so they describe the trained
//! model: metric `operator:<column>` and `share:<term>` (the weighted term over the weighted
//! total), split = the training split, variant `-`, horizon 0.

use std::fmt::Write as _;
use std::path::Path;

use graphop_wm::LossWeights;

use crate::csv::Row;
use crate::error::{Result, ResultExt as _};

/// The operator columns of `losses.csv`, with the report's heading of each.
pub const OPERATOR_COLUMNS: [(&str, &str); 7] = [
    ("one_plus_d_mean", "1+d mean"),
    ("one_plus_d_std", "1+d std"),
    ("step_ratio", "‖AB̄‖/‖ΔZ‖"),
    ("gain", "‖AB̄‖/‖B̄‖"),
    ("gate_d", "gate d"),
    ("gate_w", "gate w"),
    ("gate_s", "gate s"),
];

/// The loss terms of `losses.csv` whose shares are reported.
const TERMS: [&str; 9] = [
    "dynamics",
    "observation",
    "decode",
    "reward",
    "value",
    "q",
    "pair",
    "op",
    "policy",
];

/// Metric prefixes of the rows.
pub const OPERATOR: &str = "operator:";
/// Metric prefix of the loss-share rows.
pub const SHARE: &str = "share:";

/// Where a run's rows belong.
pub struct RunId<'a> {
    /// Family.
    pub family: &'a str,
    /// Training split.
    pub split: &'a str,
    /// Model name.
    pub model: &'a str,
    /// Seed.
    pub seed: u64,
}

/// The rows of the run in `run_dir` (none if it has no `losses.csv`), with the loss weights
/// `weights` of its objective.
pub fn rows(run_dir: &Path, id: &RunId<'_>, weights: &LossWeights) -> Result<Vec<Row>> {
    let path = run_dir.join("losses.csv");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let body: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let tail = &body[body.len() - (body.len() / 10).max(1).min(body.len())..];
    let mean =
        |name: &str| -> Result<Option<f64>> {
            let Some(c) = header.iter().position(|h| *h == name) else {
                return Ok(None);
            };
            let mut values = Vec::with_capacity(tail.len());
            for row in tail {
                match row.get(c).copied().unwrap_or("") {
                    "" => return Ok(None),
                    v => values.push(v.parse::<f64>().with_context(|| {
                        format!("{}: column `{name}` holds `{v}`", path.display())
                    })?),
                }
            }
            Ok((!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64))
        };
    let row = |metric: String, value: f64| Row {
        family: id.family.to_string(),
        split: id.split.to_string(),
        variant: "-".into(),
        model: id.model.to_string(),
        seed: id.seed,
        metric,
        horizon: 0,
        value,
    };
    let mut out = Vec::new();
    for (column, _) in OPERATOR_COLUMNS {
        if let Some(v) = mean(column)? {
            out.push(row(format!("{OPERATOR}{column}"), v));
        }
    }
    let mut weighted = Vec::new();
    for term in TERMS {
        if let Some(v) = mean(term)? {
            weighted.push((term, f64::from(weight(weights, term)) * v));
        }
    }
    let total: f64 = weighted.iter().map(|(_, v)| v.abs()).sum();
    if total > 0.0 {
        for (term, v) in weighted {
            out.push(row(format!("{SHARE}{term}"), v.abs() / total));
        }
    }
    Ok(out)
}

/// λ of a term of Eq. (total_loss).
fn weight(w: &LossWeights, term: &str) -> f32 {
    match term {
        "dynamics" => w.dynamics,
        "observation" => w.observation,
        "decode" => w.decode,
        "reward" => w.reward,
        "value" => w.value,
        "q" => w.q,
        "pair" => w.pair,
        "op" => w.op,
        "policy" => w.policy,
        _ => unreachable!("TERMS lists only loss terms"),
    }
}

/// The report's table of one family: per model (training split `train`), the operator
/// diagnostics and the loss shares, each the mean over seeds with the seeds' min–max.
pub fn section(md: &mut String, family: &str, fam: &[&Row]) -> Result<()> {
    let logged: Vec<&Row> = fam
        .iter()
        .copied()
        .filter(|r| r.metric.starts_with(OPERATOR) || r.metric.starts_with(SHARE))
        .collect();
    if logged.is_empty() {
        return Ok(());
    }
    let mut models: Vec<&str> = logged.iter().map(|r| r.model.as_str()).collect();
    models.sort_unstable();
    models.dedup();
    let cell = |model: &str, metric: &str| -> String {
        let v: Vec<f64> = logged
            .iter()
            .filter(|r| r.model == model && r.metric == metric)
            .map(|r| r.value)
            .collect();
        if v.is_empty() {
            return "–".into();
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        if v.len() > 1 {
            format!("{m:.3} [{lo:.3}, {hi:.3}]")
        } else {
            format!("{m:.3}")
        }
    };
    writeln!(md, "### {family}: operator diagnostics and loss shares\n")?;
    writeln!(
        md,
        "From the trainer's log, the last tenth of the training steps, at the first rollout \
         step; mean over seeds [min, max]. `1+d`: the diagonal of A without the graph and \
         low-rank terms (over nodes); `‖AB̄‖/‖ΔZ‖`: the predicted step's size against the target \
         step's; `‖AB̄‖/‖B̄‖`: the operator's gain on the unit-RMS basis; gates: mean |tanh g|. \
         Shares: each weighted term over the weighted total.\n"
    )?;
    let with_operator: Vec<&str> = models
        .iter()
        .copied()
        .filter(|m| {
            logged
                .iter()
                .any(|r| r.model == *m && r.metric.starts_with(OPERATOR))
        })
        .collect();
    if !with_operator.is_empty() {
        let heads: Vec<&str> = OPERATOR_COLUMNS.iter().map(|(_, h)| *h).collect();
        writeln!(md, "| model | {} |", heads.join(" | "))?;
        writeln!(md, "|---|{}", "---|".repeat(heads.len()))?;
        for m in &with_operator {
            let cells: Vec<String> = OPERATOR_COLUMNS
                .iter()
                .map(|(c, _)| cell(m, &format!("{OPERATOR}{c}")))
                .collect();
            writeln!(md, "| {m} | {} |", cells.join(" | "))?;
        }
        writeln!(md)?;
    }
    writeln!(md, "| model | {} |", TERMS.join(" | "))?;
    writeln!(md, "|---|{}", "---|".repeat(TERMS.len()))?;
    for m in &models {
        let cells: Vec<String> = TERMS
            .iter()
            .map(|t| cell(m, &format!("{SHARE}{t}")))
            .collect();
        writeln!(md, "| {m} | {} |", cells.join(" | "))?;
    }
    writeln!(md)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOG: &str = "\
step,total,dynamics,observation,decode,reward,value,q,pair,op,policy,grad_norm,skipped,one_plus_d_mean,one_plus_d_std,step_ratio,gain,gate_d,gate_w,gate_s
1,9,1,1,1,1,1,1,1,1,1,0.5,0,0.5,0.1,2,0.3,0.4,0.5,0.6
2,9,3,1,1,1,1,1,1,1,1,0.5,0,0.7,0.1,4,0.3,0.4,0.5,0.6
";

    fn id() -> RunId<'static> {
        RunId {
            family: "hopper",
            split: "train",
            model: "graphop",
            seed: 0,
        }
    }

    fn run(log: &str, tag: &str) -> Vec<Row> {
        let dir = std::env::temp_dir().join(format!("graphop-log-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("losses.csv"), log).unwrap();
        let rows = rows(&dir, &id(), &LossWeights::default()).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        rows
    }

    #[test]
    fn the_last_tenth_of_the_log_becomes_rows() {
        let rows = run(LOG, "tail");
        let get = |m: &str| rows.iter().find(|r| r.metric == m).unwrap().value;
        // Two steps: the last tenth is the last step.
        assert_eq!(get("operator:one_plus_d_mean"), 0.7);
        assert_eq!(get("operator:step_ratio"), 4.0);
        let w = LossWeights::default();
        let total = 3.0 * f64::from(w.dynamics)
            + [
                w.observation,
                w.decode,
                w.reward,
                w.value,
                w.q,
                w.pair,
                w.op,
                w.policy,
            ]
            .iter()
            .map(|&x| f64::from(x))
            .sum::<f64>();
        assert!((get("share:dynamics") - 3.0 * f64::from(w.dynamics) / total).abs() < 1e-12);
        let shares: f64 = rows
            .iter()
            .filter(|r| r.metric.starts_with(SHARE))
            .map(|r| r.value)
            .sum();
        assert!((shares - 1.0).abs() < 1e-12);
    }

    #[test]
    fn models_without_an_operator_have_no_operator_rows() {
        let log = LOG
            .replace(",0.5,0.1,2,0.3,0.4,0.5,0.6", ",,,,,,,")
            .replace(",0.7,0.1,4,0.3,0.4,0.5,0.6", ",,,,,,,");
        let rows = run(&log, "blank");
        assert!(rows.iter().all(|r| r.metric.starts_with(SHARE)));
        assert!(!rows.is_empty());
        let mut md = String::new();
        let refs: Vec<&Row> = rows.iter().collect();
        section(&mut md, "hopper", &refs).unwrap();
        assert!(md.contains("| graphop |") && !md.contains("1+d mean |"));
    }

    #[test]
    fn a_garbled_log_is_an_error_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("graphop-log-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("losses.csv"), LOG.replace("0.7", "x")).unwrap();
        let err = rows(&dir, &id(), &LossWeights::default()).unwrap_err();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(err.to_string().contains("losses.csv"), "{err}");
    }
}
