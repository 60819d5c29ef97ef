//! A user's own family: a split-table entry naming its MJCF file (a crawler that is none of
//! the benchmark's robots), its body groups and a supported task runs through the smoke
//! pipeline like a built-in family, with a metrics row for every split and model.

mod common;

use graphop::bench;

/// The benchmark's table with one more family entry, as a user would write it.
const CRAWLER: &str = r#"
[families.crawler]
model = "tests/user_family/crawler.xml"
task = "half_cheetah"
torso = "torso"
limbs = ["arm", "hand"]
distal = ["hand"]
"#;

#[test]
fn a_user_family_runs_through_the_smoke_pipeline() {
    let dir = std::env::temp_dir().join(format!("graphop-user-family-{}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    std::fs::create_dir_all(&dir).unwrap();
    let table = dir.join("splits.toml");
    let base = std::fs::read_to_string("data/splits.toml").unwrap();
    std::fs::write(&table, base.clone() + CRAWLER).unwrap();

    let out = dir.join("results");
    let mut profile = common::run_tiny("crawler", Some(&table), &out);
    common::rows_of_every_split("crawler", &out);
    let manifest = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"crawler\""));

    // A family the table does not define, and an entry whose task is unknown, are refused
    // naming the field.
    profile.families = vec!["octopus".into()];
    let err = bench::run_profile(&profile, &dir.join("unknown")).unwrap_err();
    assert!(format!("{err:#}").contains("families[0]"), "{err:#}");
    std::fs::write(&table, base + &CRAWLER.replace("half_cheetah", "swim")).unwrap();
    let err = graphop_splits::SplitTable::from_path(&table).unwrap_err();
    assert!(err.to_string().contains("task"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
