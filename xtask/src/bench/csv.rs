//! `metrics.csv`: one row per (family, split, variant, model, seed, metric, horizon, value),
//! floats written in Rust's shortest round-trip form so that equal results give equal bytes.

use std::path::Path;

use anyhow::{Context, Result, bail};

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
    fn bad_lines_name_the_line_and_field() {
        let text = format!("{HEADER}\nhopper,train,a,m,x,nmse,1,0.5\n");
        let err = format!("{:#}", parse(&text, "m.csv").unwrap_err());
        assert!(err.contains("m.csv:2") && err.contains("seed"), "{err}");
        assert!(parse("nope\n", "m.csv").is_err());
    }
}
