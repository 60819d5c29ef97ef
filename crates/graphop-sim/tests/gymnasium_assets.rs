//! Every gymnasium v5 MuJoCo asset, read from an installed `gymnasium` package, gives a
//! morphology graph whose masses and inertias are MuJoCo 2.2.2's own compile of the same
//! file (1e-9 relative), whose nodes are MuJoCo's bodies and whose edges are the joints
//! MuJoCo's arrays say are edges (non-root joints, and actuated joints of root bodies) and
//! one weld per non-root body MuJoCo gives no joint, in body order.
//!
//! The asset folder comes from `GRAPHOP_GYMNASIUM_ASSETS` (`.ci/run` sets it from a virtual
//! environment with gymnasium; by hand: `python3 -c "import gymnasium, os;
//! print(os.path.dirname(gymnasium.__file__) + '/envs/mujoco/assets')"`). Without it the
//! test fails when `CI` is set and otherwise says on stderr that it checked nothing.

use std::path::{Path, PathBuf};

use graphop_mjcf::Mjcf;
use graphop_morph::MorphologyGraph;
use graphop_sim::{FeatureLayout, Model, Transmission};

/// The files gymnasium's v5 environments load (`xml_file` defaults of `*_v5.py`).
const V5_ASSETS: [&str; 11] = [
    "ant.xml",
    "half_cheetah.xml",
    "hopper.xml",
    "humanoid.xml",
    "humanoidstandup.xml",
    "inverted_pendulum.xml",
    "inverted_double_pendulum.xml",
    "pusher_v5.xml",
    "reacher.xml",
    "swimmer.xml",
    "walker2d_v5.xml",
];

/// The asset folder, `None` (with a note) when it is not configured outside CI.
fn assets_dir() -> Option<PathBuf> {
    match std::env::var_os("GRAPHOP_GYMNASIUM_ASSETS") {
        Some(dir) => {
            let dir = PathBuf::from(dir);
            assert!(
                dir.join("ant.xml").is_file(),
                "GRAPHOP_GYMNASIUM_ASSETS={} has no ant.xml",
                dir.display()
            );
            Some(dir)
        }
        None if std::env::var_os("CI").is_some() => {
            panic!(
                "CI is set but GRAPHOP_GYMNASIUM_ASSETS is not: the gymnasium assets are untested"
            )
        }
        None => {
            eprintln!(
                "gymnasium_assets: GRAPHOP_GYMNASIUM_ASSETS is not set; no gymnasium asset checked"
            );
            None
        }
    }
}

fn relative_close(got: f64, want: f64) -> bool {
    (got - want).abs() <= 1e-9 * want.abs() || got == want
}

/// MuJoCo's view of the edges, body by body: the joints of a non-root body (a weld, `None`,
/// when it has none) and the actuated joints of a root body, in joint order.
fn mujoco_edges(model: &Model) -> Vec<Option<usize>> {
    let mut actuated = vec![false; model.njnt()];
    for a in 0..model.nu() {
        if let Transmission::Joint(j) = model.actuator_transmission(a) {
            actuated[j] = true;
        }
    }
    let mut edges = Vec::new();
    for body in 1..model.nbody() {
        let root = model.body_parentid()[body] == 0;
        let joints: Vec<usize> = (0..model.njnt())
            .filter(|&j| model.jnt_bodyid()[j] as usize == body)
            .collect();
        if joints.is_empty() && !root {
            edges.push(None);
        }
        edges.extend(
            joints
                .into_iter()
                .filter(|&j| !root || actuated[j])
                .map(Some),
        );
    }
    edges
}

fn check_asset(path: &Path) {
    let file = path.display();
    let graph = MorphologyGraph::from_mjcf(
        &Mjcf::parse_file(path).unwrap_or_else(|e| panic!("{file}: {e}")),
    )
    .unwrap_or_else(|e| panic!("{file}: {e}"));
    let model = Model::from_xml_file(path).unwrap_or_else(|e| panic!("{file}: MuJoCo: {e}"));
    assert_eq!(graph.nodes.len(), model.nbody() - 1, "{file}: nodes");
    for (i, node) in graph.nodes.iter().enumerate() {
        let body = i + 1;
        // An unnamed body's node is named by its element path.
        let name = model.body_name(body).unwrap_or(node.name.as_str());
        assert_eq!(node.name, name, "{file}: body {body}");
        let mass = model.body_mass()[body];
        assert!(
            relative_close(node.mass, mass),
            "{file}/{name}: mass {} vs MuJoCo {mass}",
            node.mass
        );
        for k in 0..3 {
            let inertia = model.body_inertia()[body][k];
            assert!(
                relative_close(node.inertia[k], inertia),
                "{file}/{name}: inertia[{k}] {} vs MuJoCo {inertia}",
                node.inertia[k]
            );
        }
        let parent = model.body_parentid()[body] as usize;
        assert_eq!(node.parent, parent.checked_sub(1), "{file}/{name}: parent");
    }
    let edges = mujoco_edges(&model);
    let ours: Vec<Option<usize>> = graph.joint_edges.iter().map(|e| e.joint_id).collect();
    assert_eq!(
        ours, edges,
        "{file}: joint edges (MuJoCo joint ids, None: weld)"
    );
    for e in &graph.joint_edges {
        let body = match e.joint_id {
            Some(j) => model.jnt_bodyid()[j] as usize,
            None => e.child + 1,
        };
        assert_eq!(e.child + 1, body, "{file}/{}: child", e.name);
        assert_eq!(
            e.parent.map_or(0, |p| p + 1),
            model.body_parentid()[body] as usize,
            "{file}/{}: parent",
            e.name
        );
    }
    let welds = ours.iter().filter(|j| j.is_none()).count();
    assert_eq!(
        graph.joint_edges.len() - welds + graph.root_joints.len(),
        model.njnt(),
        "{file}: every joint is an edge or a root joint"
    );
    assert_eq!(graph.actuator_edges.len(), model.nu(), "{file}: actuators");
    let layout = FeatureLayout::new(&model).unwrap_or_else(|e| panic!("{file}: {e}"));
    assert_eq!(
        (layout.n_nodes(), layout.n_edges()),
        (graph.nodes.len(), graph.joint_edges.len()),
        "{file}: dynamic features"
    );
    eprintln!(
        "{file}: {} nodes, {} joint edges ({welds} welds, {} from the world), {} actuators, {} root joints, {} trees",
        graph.nodes.len(),
        graph.joint_edges.len(),
        graph
            .joint_edges
            .iter()
            .filter(|e| e.parent.is_none())
            .count(),
        graph.actuator_edges.len(),
        graph.root_joints.len(),
        graph.roots.len()
    );
}

#[test]
fn every_gymnasium_v5_asset_matches_mujoco() {
    let Some(dir) = assets_dir() else { return };
    for name in V5_ASSETS {
        check_asset(&dir.join(name));
    }
}
