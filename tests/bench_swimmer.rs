//! Swimmer (gymnasium's Swimmer-v5, a root in the horizontal plane and no joint damping to
//! vary) runs through the smoke pipeline: paired segments at the aligned pose without a
//! lift, the observation's one root position column, its four quantities only; and its
//! `topology` split (a fourth segment), scored for the graph model and "n/a" for the MLP.

mod common;

#[test]
fn swimmer_runs_through_the_smoke_pipeline() {
    let dir = std::env::temp_dir().join(format!("graphop-swimmer-{}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    let out = dir.join("results");
    common::run_tiny_with("swimmer", None, &out, |p| p.splits.topology = 2);
    let rows = common::rows_of_every_split("swimmer", &out);
    // The topology split: two variants with a fourth segment, scored for the graph model,
    // `sim-true` at zero (the variant's own simulator), no other simulator reference.
    let topo = |model: &str| {
        rows.iter()
            .filter(|r| r.split == "topology" && r.metric == "nmse" && r.model == model)
            .collect::<Vec<_>>()
    };
    let variants: std::collections::BTreeSet<&str> =
        topo("graphop").iter().map(|r| r.variant.as_str()).collect();
    assert_eq!(variants.len(), 2);
    assert!(topo("sim-true").iter().all(|r| r.value < 1e-6));
    assert!(topo("sim-blind").is_empty() && topo("mlp").is_empty());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("### swimmer / topology (2 variants)"));
    assert!(
        report.contains("| mlp | n/a: input and output widths fixed by the training topology |")
    );
    assert!(report.contains("| sim-blind | n/a: no training morphology"));
    // No variant varies joint damping (the canonical joints have none).
    assert!(
        rows.iter()
            .filter(|r| r.metric == "multiplier:joint_damping")
            .all(|r| r.value == 1.0)
    );
    assert!(
        rows.iter()
            .any(|r| r.metric == "multiplier:link_length" && r.value != 1.0)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
