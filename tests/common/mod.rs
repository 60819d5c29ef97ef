//! Shared checks of the pipeline tests that run one family through the smoke pipeline.

use std::collections::BTreeSet;
use std::path::Path;

use graphop::bench;

/// Runs `tests/bench_tiny.toml` on `family` with the `graphop` and `mlp` models (and, if
/// given, another split table) into `out`.
// Each test binary compiles this module; bench_swimmer calls `run_tiny_with` only.
#[allow(dead_code)]
pub fn run_tiny(family: &str, table: Option<&Path>, out: &Path) -> bench::profile::Profile {
    run_tiny_with(family, table, out, |_| {})
}

/// [`run_tiny`] with the profile changed by `edit` first.
pub fn run_tiny_with(
    family: &str,
    table: Option<&Path>,
    out: &Path,
    edit: impl FnOnce(&mut bench::profile::Profile),
) -> bench::profile::Profile {
    let mut profile = bench::profile::Profile::load(Path::new("tests/bench_tiny.toml")).unwrap();
    profile.families = vec![family.into()];
    profile.table = table.map(Path::to_path_buf);
    profile
        .models
        .retain(|m| m.name == "graphop" || m.name == "mlp");
    edit(&mut profile);
    bench::run_profile(&profile, out).unwrap();
    profile
}

/// The rows of `out/metrics.csv`, after checking that `family` has an `nmse` row for every
/// split and model (on the `topology` split, when generated, the graph model's and no
/// MLP's) and that every value is finite and of `family`.
pub fn rows_of_every_split(family: &str, out: &Path) -> Vec<bench::csv::Row> {
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    let rows = bench::csv::parse(&csv, "metrics.csv").unwrap();
    let cells: BTreeSet<(String, String)> = rows
        .iter()
        .filter(|r| r.family == family && r.metric == "nmse")
        .map(|r| (r.split.clone(), r.model.clone()))
        .collect();
    let topology = graphop_splits::Split::Topology;
    let has_topology = cells.iter().any(|(s, _)| *s == topology.name());
    assert!(!cells.contains(&(topology.to_string(), "mlp".to_string())));
    for split in graphop_splits::Split::ALL {
        let models: &[&str] = match split {
            s if s == topology && !has_topology => continue,
            s if s == topology => &["graphop", bench::pipeline::NO_CHANGE],
            _ => &["graphop", "mlp", bench::pipeline::NO_CHANGE],
        };
        for &model in models {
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
