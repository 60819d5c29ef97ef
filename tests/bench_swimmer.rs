//! Swimmer (gymnasium's Swimmer-v5, a root in the horizontal plane and no joint damping to
//! vary) runs through the smoke pipeline: paired segments at the aligned pose without a
//! lift, the observation's one root position column, its four quantities only.

mod common;

#[test]
fn swimmer_runs_through_the_smoke_pipeline() {
    let dir = std::env::temp_dir().join(format!("graphop-swimmer-{}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    let out = dir.join("results");
    common::run_tiny("swimmer", None, &out);
    let rows = common::rows_of_every_split("swimmer", &out);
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
