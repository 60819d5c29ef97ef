//! Ant (gymnasium's Ant-v5: a free root, four hip links welded to the torso) runs through
//! the smoke pipeline: 13 nodes joined by 12 edges (4 welds), the scored observation
//! `qpos[2..] ++ qvel` without the contact forces, all five quantities.

mod common;

#[test]
fn ant_runs_through_the_smoke_pipeline() {
    let dir = std::env::temp_dir().join(format!("graphop-ant-{}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    let out = dir.join("results");
    common::run_tiny("ant", None, &out);
    let rows = common::rows_of_every_split("ant", &out);
    // Every limb hinge of Ant is damped, so joint damping is varied.
    assert!(
        rows.iter()
            .any(|r| r.metric == "multiplier:joint_damping" && r.value != 1.0)
    );
    // The simulator of the variant itself predicts its own data (the scored layout is the
    // one the datasets recorded).
    assert!(
        rows.iter()
            .filter(|r| r.model == "sim-true" && r.metric == "nmse")
            .all(|r| r.value < 1e-12)
    );
    // A variant's dataset: 12 edges with the 4 welds, 27 observation columns.
    let variant = std::fs::read_dir(out.join("data").join("ant"))
        .unwrap()
        .map(|f| f.unwrap().path())
        .find(|p| {
            !p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("pair_")
        })
        .unwrap();
    let d = graphop_splits::VariantDataset::load(&variant).unwrap().data;
    assert_eq!((d.n_nodes, d.n_edges, d.obs_dim), (13, 12, 27));
    assert_eq!(d.statics.topology().welds(), [0, 3, 6, 9]);
    std::fs::remove_dir_all(&dir).unwrap();
}
