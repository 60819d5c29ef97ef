//! `metrics.csv`: one row per (family, split, variant, model, seed, metric, horizon, value),
//! floats written in Rust's shortest round-trip form so that equal results give equal bytes.

use std::path::Path;

use crate::error::{Result, ResultExt as _, bail};
use graphop_splits::{Quantity, Variant};

/// The header line.
pub const HEADER: &str = "family,split,variant,model,seed,metric,horizon,value";

/// One metric value.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Family name.
    pub family: String,
    /// Split name.
    pub split: String,
    /// Variant id.
    pub variant: String,
    /// Model name.
    pub model: String,
    /// Training seed.
    pub seed: u64,
    /// Metric name (`nmse`: the normalized H-step squared error).
    pub metric: String,
    /// Horizon H (0 where a metric has none).
    pub horizon: usize,
    /// The value.
    pub value: f64,
}

impl Row {
    /// The CSV line (without newline).
    pub fn line(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{}",
            self.family,
            self.split,
            self.variant,
            self.model,
            self.seed,
            self.metric,
            self.horizon,
            self.value
        )
    }

    /// Parses one CSV line; `origin` names file and line in errors.
    pub fn parse(line: &str, origin: &str) -> Result<Row> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 8 {
            bail!("{origin}: expected 8 fields, got {}", f.len());
        }
        let value: f64 = f[7]
            .parse()
            .with_context(|| format!("{origin}: field `value` {:?}", f[7]))?;
        if !value.is_finite() {
            bail!("{origin}: field `value` is not finite");
        }
        Ok(Row {
            family: f[0].into(),
            split: f[1].into(),
            variant: f[2].into(),
            model: f[3].into(),
            seed: f[4]
                .parse()
                .with_context(|| format!("{origin}: field `seed` {:?}", f[4]))?,
            metric: f[5].into(),
            horizon: f[6]
                .parse()
                .with_context(|| format!("{origin}: field `horizon` {:?}", f[6]))?,
            value,
        })
    }
}

/// Model name of rows that describe a variant rather than a model's result.
pub const NO_MODEL: &str = "-";

/// Metric prefix of the family-wide multiplier rows: `multiplier:<quantity>`.
pub const MULTIPLIER: &str = "multiplier:";

/// Metric prefix of the override rows: `override:<group>:<quantity>`.
pub const OVERRIDE: &str = "override:";

/// Rows describing the morphology of each variant, so that the report can place every result
/// on its multipliers from `metrics.csv` alone: one `multiplier:<quantity>` row per quantity
/// (the family-wide multiplier) and one `override:<group>:<quantity>` row per override (the
/// factor on that body group), each with model [`NO_MODEL`], seed 0 and horizon 0. `split`
/// is the variant's split unless `split` is given (diagnostic variants).
pub fn multiplier_rows<'a>(
    family: &str,
    variants: impl IntoIterator<Item = &'a Variant>,
    split: Option<&str>,
) -> Vec<Row> {
    let mut rows = Vec::new();
    for v in variants {
        let row = |metric: String, value: f64| Row {
            family: family.to_string(),
            split: split.map_or_else(|| v.split.to_string(), str::to_string),
            variant: v.id.clone(),
            model: NO_MODEL.to_string(),
            seed: 0,
            metric,
            horizon: 0,
            value,
        };
        for q in Quantity::ALL {
            rows.push(row(
                format!("{MULTIPLIER}{q}"),
                v.morphology.multipliers().get(q),
            ));
        }
        for o in v.morphology.overrides() {
            rows.push(row(
                format!("{OVERRIDE}{}:{}", o.group.name(), o.quantity),
                o.value,
            ));
        }
    }
    rows
}

/// The factor of `quantity` a variant's rows describe: its override on a body group when it
/// has one (the factor that differs from the rest of the robot), else its multiplier.
pub fn factor_of(rows: &[&Row], quantity: Quantity) -> Option<f64> {
    let over = rows
        .iter()
        .find(|r| r.metric.starts_with(OVERRIDE) && r.metric.ends_with(&format!(":{quantity}")));
    over.or_else(|| {
        rows.iter()
            .find(|r| r.metric == format!("{MULTIPLIER}{quantity}"))
    })
    .map(|r| r.value)
}

/// The file contents of `rows` (header first).
pub fn render(rows: &[Row]) -> String {
    let mut out = String::with_capacity(64 * (rows.len() + 1));
    out.push_str(HEADER);
    out.push('\n');
    for r in rows {
        out.push_str(&r.line());
        out.push('\n');
    }
    out
}

/// `rows` as a sealed cache file: a first line `# <label>=<key> sha256=<hash of the rest>`,
/// then the CSV. [`unseal`] gives the rows back only when both the key and the hash match,
/// so a hand-edited or truncated cache is never used.
pub fn seal(label: &str, key: &str, rows: &[Row]) -> String {
    let body = render(rows);
    format!(
        "# {label}={key} sha256={}\n{body}",
        graphop_splits::sha256_hex(&body)
    )
}

/// Why a sealed file cannot be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Unsealed {
    /// It was written for another key (another profile, run or configuration).
    OtherKey,
    /// Its contents do not match its hash (edited, truncated or corrupted), or it has none.
    Corrupted,
}

/// The CSV body of a file written by [`seal`] with `label` and `key`.
pub fn unseal<'a>(text: &'a str, label: &str, key: &str) -> std::result::Result<&'a str, Unsealed> {
    let (first, body) = text.split_once('\n').ok_or(Unsealed::Corrupted)?;
    let rest = first
        .strip_prefix(&format!("# {label}={key}"))
        .ok_or(Unsealed::OtherKey)?;
    let hash = rest.strip_prefix(" sha256=").ok_or(Unsealed::Corrupted)?;
    if hash != graphop_splits::sha256_hex(body) {
        return Err(Unsealed::Corrupted);
    }
    Ok(body)
}

/// Parses file contents written by [`render`].
pub fn parse(text: &str, origin: &str) -> Result<Vec<Row>> {
    let mut lines = text.lines();
    match lines.next() {
        Some(h) if h == HEADER => {}
        other => bail!("{origin}:1: expected header {HEADER:?}, got {other:?}"),
    }
    lines
        .enumerate()
        .map(|(i, l)| Row::parse(l, &format!("{origin}:{}", i + 2)))
        .collect()
}

/// Reads a metrics file.
pub fn read(path: &Path) -> Result<Vec<Row>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse(&text, &path.display().to_string())
}

#[cfg(test)]
mod seal_tests {
    use super::*;

    #[test]
    fn regression_an_edited_cache_is_refused() {
        let row = Row {
            family: "hopper".into(),
            split: "train".into(),
            variant: "v".into(),
            model: "mlp".into(),
            seed: 0,
            metric: "nmse".into(),
            horizon: 1,
            value: 0.25,
        };
        let text = seal("key", "abc", std::slice::from_ref(&row));
        assert_eq!(
            parse(unseal(&text, "key", "abc").unwrap(), "t").unwrap(),
            vec![row]
        );
        assert_eq!(unseal(&text, "key", "xyz"), Err(Unsealed::OtherKey));
        let edited = text.replace("0.25", "0.15");
        assert_eq!(unseal(&edited, "key", "abc"), Err(Unsealed::Corrupted));
        let truncated = &text[..text.len() - 3];
        assert_eq!(unseal(truncated, "key", "abc"), Err(Unsealed::Corrupted));
        let unsigned = format!("# key=abc\n{}", render(&[]));
        assert_eq!(unseal(&unsigned, "key", "abc"), Err(Unsealed::Corrupted));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip_exactly() {
        let rows = vec![Row {
            family: "hopper".into(),
            split: "train".into(),
            variant: "abc".into(),
            model: "mlp-context".into(),
            seed: 3,
            metric: "nmse".into(),
            horizon: 25,
            value: 0.1 + 0.2,
        }];
        let text = render(&rows);
        assert_eq!(parse(&text, "m").unwrap(), rows);
        assert_eq!(render(&parse(&text, "m").unwrap()), text);
    }

    #[test]
    fn multiplier_rows_round_trip_and_give_each_factor() {
        use graphop_splits::{BodyGroup, Morphology, Multipliers, Override, Split};
        let morphology = Morphology::new(
            Multipliers::one_factor(Quantity::ActuatorGear, 0.7),
            vec![Override {
                group: BodyGroup::Distal,
                quantity: Quantity::LinkLength,
                value: 1.25,
            }],
        )
        .unwrap();
        let v = Variant {
            id: morphology.id("hopper"),
            split: Split::Composition,
            morphology,
            nearest_train_distance: 0.4,
        };
        let rows = multiplier_rows("hopper", [&v], None);
        assert_eq!(rows.len(), Quantity::COUNT + 1);
        assert!(
            rows.iter()
                .all(|r| r.split == "composition" && r.model == NO_MODEL)
        );
        let back = parse(&render(&rows), "m").unwrap();
        assert_eq!(back, rows);
        let refs: Vec<&Row> = back.iter().collect();
        assert_eq!(factor_of(&refs, Quantity::ActuatorGear), Some(0.7));
        assert_eq!(factor_of(&refs, Quantity::LinkLength), Some(1.25));
        assert_eq!(factor_of(&refs, Quantity::TorsoMass), Some(1.0));
        assert_eq!(factor_of(&[], Quantity::TorsoMass), None);
        let diag = multiplier_rows("hopper", [&v], Some("diagnostic"));
        assert!(diag.iter().all(|r| r.split == "diagnostic"));
    }

    #[test]
    fn bad_lines_name_the_line_and_field() {
        let text = format!("{HEADER}\nhopper,train,a,m,x,nmse,1,0.5\n");
        let err = parse(&text, "m.csv").unwrap_err().chain();
        assert!(err.contains("m.csv:2") && err.contains("seed"), "{err}");
        assert!(parse("nope\n", "m.csv").is_err());
    }
}
