//! End to end: the `bench-splits` pipeline (the graphop-bench crate)
//! on a tiny profile writes a `metrics.csv` with prediction-error and planning-return rows for
//! every (family, split, model) — the random policy's on every split, the oracle's on its
//! splits — a rerun in the same directory reuses every finished stage and reproduces it byte
//! for byte, and running every unit separately (as `bench-cell` does, in reverse order) into
//! another directory and merging (as `report` does) gives the same bytes too. `report`
//! regenerates `report.md` from `metrics.csv` alone, and every figure's labels read (no two
//! overlap) with a PNG beside each SVG.

use graphop::bench;

use std::collections::BTreeSet;
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("graphop-bench-smoke-{}-{name}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    dir
}

/// Every figure of the report: no two labels' (estimated) boxes intersect, none leaves the
/// canvas, and a PNG sits beside the SVG.
fn figures_read(dir: &std::path::Path) {
    let mut svgs = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "svg") {
            continue;
        }
        let svg = std::fs::read_to_string(&path).unwrap();
        let problems = bench::figures::label_problems(&svg).unwrap();
        assert!(problems.is_empty(), "{}: {problems:#?}", path.display());
        let png = std::fs::read(path.with_extension("png")).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{}", path.display());
        svgs += 1;
    }
    assert!(svgs >= 10, "only {svgs} figures in {}", dir.display());
}

/// The splits `tests/bench_tiny.toml` generates: all but `topology` (tests/bench_swimmer.rs
/// covers that one).
fn profile_splits() -> impl Iterator<Item = graphop_splits::Split> {
    graphop_splits::Split::ALL
        .into_iter()
        .filter(|s| *s != graphop_splits::Split::Topology)
}

#[test]
fn smoke_pipeline_covers_every_cell_and_is_byte_reproducible() {
    let profile =
        bench::profile::Profile::load(std::path::Path::new("tests/bench_tiny.toml")).unwrap();
    let (a, b) = (scratch("a"), scratch("b"));

    bench::run_profile(&profile, &a).unwrap();
    let first = std::fs::read(a.join("metrics.csv")).unwrap();
    let rows = bench::csv::parse(std::str::from_utf8(&first).unwrap(), "metrics.csv").unwrap();

    let cells: BTreeSet<(String, String, String)> = rows
        .iter()
        .map(|r| (r.family.clone(), r.split.clone(), r.model.clone()))
        .collect();
    let mut models: Vec<String> = profile.models.iter().map(|m| m.name.clone()).collect();
    models.push(bench::pipeline::NO_CHANGE.to_string());
    for family in &profile.families {
        for split in profile_splits() {
            for model in &models {
                let key = (family.clone(), split.to_string(), model.clone());
                assert!(cells.contains(&key), "no metrics row for {key:?}");
            }
        }
    }
    // Planning returns: every trained model and the random policy on every split, the
    // oracle on its splits, one row per planned variant.
    let planning = &profile.planning;
    assert!(planning.episodes > 0 && planning.oracle_episodes > 0);
    let returns: BTreeSet<(String, String, String)> = rows
        .iter()
        .filter(|r| r.metric == bench::planning::RETURN)
        .map(|r| (r.family.clone(), r.split.clone(), r.model.clone()))
        .collect();
    let mut planners: Vec<String> = profile.models.iter().map(|m| m.name.clone()).collect();
    planners.push(bench::planning::RANDOM.to_string());
    for family in &profile.families {
        for split in profile_splits() {
            for model in &planners {
                let key = (family.clone(), split.to_string(), model.clone());
                assert!(returns.contains(&key), "no planning return for {key:?}");
            }
            let oracle = (family.clone(), split.to_string(), "oracle".to_string());
            assert_eq!(
                returns.contains(&oracle),
                planning.oracle_splits.contains(&split),
                "{oracle:?}"
            );
        }
    }
    for r in &rows {
        assert!(r.value.is_finite(), "{r:?}");
        match r.metric.as_str() {
            "nmse" => {
                assert!(r.value >= 0.0, "{r:?}");
                assert!(profile.eval.horizons.contains(&r.horizon), "{r:?}");
            }
            "episode_length" => {
                assert_eq!(r.horizon, 0, "{r:?}");
                assert!(
                    r.value >= 1.0 && r.value <= planning.max_steps as f64,
                    "{r:?}"
                );
            }
            "return" | "return_normalized" => assert_eq!(r.horizon, 0, "{r:?}"),
            // The rows of other stages (diagnostics, multipliers) are checked by their modules.
            _ => {}
        }
    }
    for file in ["manifest.json", "report.md"] {
        assert!(a.join(file).is_file(), "{file} missing");
    }
    figures_read(&a.join("figures"));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("manifest.json")).unwrap()).unwrap();
    assert!(
        manifest["families"]["hopper"]["splits"]["variants"]
            .as_array()
            .is_some_and(|v| !v.is_empty())
    );

    // Rerun in place: every stage is reused, the file is identical.
    bench::run_profile(&profile, &a).unwrap();
    assert_eq!(
        std::fs::read(a.join("metrics.csv")).unwrap(),
        first,
        "rerun changed metrics.csv"
    );

    // From scratch elsewhere, one unit at a time in reverse order (what the cells of a Slurm
    // array do), then the merge of `report`: identical bytes.
    use bench::slurm::{Unit, finish, run_unit};
    for family in profile.families.iter().rev() {
        run_unit(&profile, family, &Unit::Reference, &b).unwrap();
        for spec in profile.models.iter().rev() {
            for &seed in profile.seeds.iter().rev() {
                let unit = Unit::Cell {
                    model: spec.name.clone(),
                    seed,
                };
                run_unit(&profile, family, &unit, &b).unwrap();
            }
        }
    }
    finish(&b).unwrap();
    assert_eq!(
        std::fs::read(b.join("metrics.csv")).unwrap(),
        first,
        "separate cells merged differ from bench-splits"
    );

    // The report from metrics.csv alone equals the pipeline's.
    let report = std::fs::read(a.join("report.md")).unwrap();
    std::fs::remove_file(a.join("report.md")).unwrap();
    bench::report::write(&a, &rows).unwrap();
    let regenerated = std::fs::read_to_string(a.join("report.md")).unwrap();
    let original = String::from_utf8(report).unwrap();
    assert_eq!(regenerated, original);

    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}
