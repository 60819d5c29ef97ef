//! Shared checks of the pipeline tests that run one family through the smoke pipeline.

use std::collections::BTreeSet;
use std::path::Path;

use graphop::bench;

/// Runs `tests/bench_tiny.toml` on `family` with the `graphop` and `mlp` models (and, if
/// given, another split table) into `out`.
pub fn run_tiny(family: &str, table: Option<&Path>, out: &Path) -> bench::profile::Profile {
    let mut profile = bench::profile::Profile::load(Path::new("tests/bench_tiny.toml")).unwrap();
    profile.families = vec![family.into()];
    profile.table = table.map(Path::to_path_buf);
    profile
        .models
        .retain(|m| m.name == "graphop" || m.name == "mlp");
    bench::run_profile(&profile, out).unwrap();
    profile
}

/// The rows of `out/metrics.csv`, after checking that `family` has an `nmse` row for every
/// split and model and that every value is finite and of `family`.
pub fn rows_of_every_split(family: &str, out: &Path) -> Vec<bench::csv::Row> {
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let rows = bench::csv::parse(&csv, "metrics.csv").unwrap();
    let cells: BTreeSet<(String, String)> = rows
        .iter()
        .filter(|r| r.family == family && r.metric == "nmse")
        .map(|r| (r.split.clone(), r.model.clone()))
        .collect();
    for split in graphop_splits::Split::ALL {
        for model in ["graphop", "mlp", bench::pipeline::NO_CHANGE] {
            let key = (split.to_string(), model.to_string());
            assert!(cells.contains(&key), "no {family} nmse row for {key:?}");
        }
    }
    assert!(
        rows.iter()
            .all(|r| r.family == family && r.value.is_finite())
    );
    rows
}
