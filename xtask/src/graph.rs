//! `cargo xtask graph <model.xml> [--json [--mask]]`: the morphology graph of an MJCF
//! model — body nodes (MuJoCo body order, world excluded), joint edges and actuator edges
//! with their static attributes — as tables or as JSON.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use graphop_mjcf::Mjcf;
use graphop_morph::{EDGE_STATIC_NAMES, MorphologyGraph, NODE_STATIC_NAMES};
use serde::Serialize;

/// Arguments of `cargo xtask graph`.
#[derive(clap::Args)]
pub struct GraphArgs {
    /// MJCF model file, e.g. `data/models/hopper.xml`.
    #[arg(value_parser = crate::paths::from_caller)]
    pub model: PathBuf,
    /// Print JSON (keys `nodes`, `joint_edges`, `actuator_edges`, `incidence` as
    /// `{rows, columns, entries: [[node, edge, ±1], …]}`, …) instead of tables. A model
    /// with several bodies on the world also has `roots` (the root nodes), and each of its
    /// `root_joints` names its `node`; an edge from the world has `"parent": null`.
    #[arg(long)]
    pub json: bool,
    /// With `--json`: add `mask` to `node_static` and `edge_static`, rows of 1 (the
    /// attribute exists) and 0 (the body or joint has no such attribute; its value is 0).
    #[arg(long, requires = "json")]
    pub mask: bool,
}

/// Static attribute rows with their column names (and, on request, their mask).
#[derive(Serialize)]
struct Attributes<'a> {
    columns: &'a [&'a str],
    rows: Vec<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    mask: Option<Vec<Vec<u8>>>,
}

/// A root joint, with its node when the graph has several roots.
#[derive(Serialize)]
struct RootJointJson<'a> {
    #[serde(flatten)]
    joint: &'a graphop_morph::RootJoint,
    #[serde(skip_serializing_if = "Option::is_none")]
    node: Option<usize>,
}

/// A sparse matrix: its shape and its nonzero entries as `[row, column, value]`.
#[derive(Serialize)]
struct Incidence {
    rows: usize,
    columns: usize,
    entries: Vec<(usize, usize, f64)>,
}

#[derive(Serialize)]
struct GraphJson<'a> {
    model: Option<&'a str>,
    nodes: &'a [graphop_morph::BodyNode],
    joint_edges: &'a [graphop_morph::JointEdge],
    actuator_edges: &'a [graphop_morph::ActuatorEdge],
    root_joints: Vec<RootJointJson<'a>>,
    /// The root node of each tree, for a forest only.
    #[serde(skip_serializing_if = "Option::is_none")]
    roots: Option<&'a [usize]>,
    /// Oriented incidence matrix N × |E_joint| (+1 parent, −1 child), sparse.
    incidence: Incidence,
    node_static: Attributes<'a>,
    edge_static: Attributes<'a>,
}

/// Builds the graph of `args.model` and prints it.
pub fn run(args: GraphArgs) -> Result<()> {
    let model = Mjcf::parse_file(&args.model)
        .with_context(|| format!("cannot read {}", args.model.display()))?;
    let graph = MorphologyGraph::from_mjcf(&model)
        .with_context(|| format!("cannot build the graph of {}", args.model.display()))?;
    let text = if args.json {
        json(&graph, args.mask)?
    } else {
        tables(&graph)
    };
    print!("{text}");
    Ok(())
}

/// Mask rows as 0/1.
fn bits<const N: usize>(rows: Vec<[bool; N]>) -> Vec<Vec<u8>> {
    rows.iter()
        .map(|r| r.iter().map(|&b| u8::from(b)).collect())
        .collect()
}

fn json(g: &MorphologyGraph, mask: bool) -> Result<String> {
    let forest = g.roots.len() > 1;
    let doc = GraphJson {
        model: g.model.as_deref(),
        nodes: &g.nodes,
        joint_edges: &g.joint_edges,
        actuator_edges: &g.actuator_edges,
        root_joints: g
            .root_joints
            .iter()
            .map(|joint| RootJointJson {
                joint,
                node: forest.then_some(joint.node),
            })
            .collect(),
        roots: forest.then_some(g.roots.as_slice()),
        incidence: Incidence {
            rows: g.nodes.len(),
            columns: g.joint_edges.len(),
            entries: g.incidence_entries(),
        },
        node_static: Attributes {
            columns: &NODE_STATIC_NAMES,
            rows: g.node_static().iter().map(|r| r.to_vec()).collect(),
            mask: mask.then(|| bits(g.node_static_mask())),
        },
        edge_static: Attributes {
            columns: &EDGE_STATIC_NAMES,
            rows: g.edge_static().iter().map(|r| r.to_vec()).collect(),
            mask: mask.then(|| bits(g.edge_static_mask())),
        },
    };
    let mut s = serde_json::to_string_pretty(&doc)?;
    s.push('\n');
    Ok(s)
}

fn fmt3(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.6}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The graph as text tables: a summary, the root joints, then nodes, joint edges and
/// actuator edges.
fn tables(g: &MorphologyGraph) -> String {
    let mut out = String::new();
    summary_lines(&mut out, g);
    node_table(&mut out, g);
    joint_table(&mut out, g);
    actuator_table(&mut out, g);
    out
}

/// The name of a node, `world` for none.
fn node_name(g: &MorphologyGraph, i: Option<usize>) -> String {
    i.map_or_else(|| "world".to_string(), |i| g.nodes[i].name.clone())
}

/// The counts and each root's joints.
fn summary_lines(out: &mut String, g: &MorphologyGraph) {
    let _ = writeln!(
        out,
        "model {}: {} nodes, {} joint edges, {} actuator edges, {} body types",
        g.model.as_deref().unwrap_or("-"),
        g.nodes.len(),
        g.joint_edges.len(),
        g.actuator_edges.len(),
        g.num_body_types
    );
    for &root in &g.roots {
        let _ = writeln!(
            out,
            "root joints (state of node {}): {}",
            g.nodes[root].name,
            g.root_joints
                .iter()
                .filter(|j| j.node == root)
                .map(|j| format!("{} ({})", j.name, j.kind.keyword()))
                .reduce(|a, b| format!("{a}, {b}"))
                .unwrap_or_else(|| "none".to_string())
        );
    }
}

/// One row per body node: parent, type, mass, principal inertia, primary geom, pose.
fn node_table(out: &mut String, g: &MorphologyGraph) {
    let _ = writeln!(out, "\nnodes");
    let _ = writeln!(
        out,
        "{:>3} {:<12} {:<12} {:>4} {:>12} {:<38} {:<9} {:<26} {:>3}/{:<3} {:<26} quat",
        "#",
        "name",
        "parent",
        "type",
        "mass",
        "inertia (principal)",
        "geom",
        "size",
        "ct",
        "ca",
        "pos"
    );
    for (i, n) in g.nodes.iter().enumerate() {
        let (kind, size, ct, ca) = n.geom.as_ref().map_or(("-", String::new(), 0, 0), |geom| {
            (
                geom.kind.keyword(),
                fmt3(&geom.size),
                geom.contype,
                geom.conaffinity,
            )
        });
        let _ = writeln!(
            out,
            "{i:>3} {:<12} {:<12} {:>4} {:>12.9} {:<38} {:<9} {:<26} {:>3}/{:<3} {:<26} {}",
            n.name,
            node_name(g, n.parent),
            n.body_type,
            n.mass,
            fmt3(&n.inertia),
            kind,
            size,
            ct,
            ca,
            fmt3(&n.pos),
            fmt3(&n.quat)
        );
    }
}

/// One row per joint edge: parent and child, type, axis, origin, range, damping,
/// armature, stiffness and actuator.
fn joint_table(out: &mut String, g: &MorphologyGraph) {
    let _ = writeln!(out, "\njoint edges (parent -> child)");
    let _ = writeln!(
        out,
        "{:>3} {:<18} {:<26} {:<6} {:<26} {:<26} {:<22} {:>8} {:>8} {:>9} {:>8}",
        "#",
        "joint",
        "parent -> child",
        "type",
        "axis",
        "origin",
        "range",
        "damping",
        "armature",
        "stiffness",
        "actuator"
    );
    for (i, e) in g.joint_edges.iter().enumerate() {
        let act = e
            .actuator
            .map_or_else(|| "-".to_string(), |a| a.to_string());
        let _ = writeln!(
            out,
            "{i:>3} {:<18} {:<26} {:<6} {:<26} {:<26} {:<22} {:>8} {:>8} {:>9} {:>8}",
            e.name,
            format!("{} -> {}", node_name(g, e.parent), g.nodes[e.child].name),
            e.kind.keyword(),
            fmt3(&e.axis),
            fmt3(&e.origin),
            fmt3(&e.range),
            e.damping,
            e.armature,
            e.stiffness,
            act
        );
    }
}

/// One row per actuator edge: name, joint edge, gear and control range.
fn actuator_table(out: &mut String, g: &MorphologyGraph) {
    let _ = writeln!(out, "\nactuator edges");
    let _ = writeln!(
        out,
        "{:>3} {:<12} {:<18} {:>8} {:<20}",
        "#", "name", "joint edge", "gear", "ctrlrange"
    );
    for (i, a) in g.actuator_edges.iter().enumerate() {
        let _ = writeln!(
            out,
            "{i:>3} {:<12} {:<18} {:>8} {:<20}",
            a.name.as_deref().unwrap_or("-"),
            format!("{} ({})", a.joint_edge, g.joint_edges[a.joint_edge].name),
            a.gear,
            fmt3(&a.ctrlrange)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(name: &str) -> MorphologyGraph {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../data/models")
            .join(format!("{name}.xml"));
        MorphologyGraph::from_mjcf(&Mjcf::parse_file(&path).unwrap()).unwrap()
    }

    #[test]
    fn json_has_the_documented_keys_and_counts() {
        for (name, counts) in [
            ("hopper", (4, 3, 3)),
            ("walker2d", (7, 6, 6)),
            ("half_cheetah", (7, 6, 6)),
        ] {
            let g = graph(name);
            let doc: serde_json::Value = serde_json::from_str(&json(&g, false).unwrap()).unwrap();
            let len = |k: &str| doc[k].as_array().unwrap().len();
            assert_eq!(
                (len("nodes"), len("joint_edges"), len("actuator_edges")),
                counts,
                "{name}"
            );
            let first = &doc["nodes"][0];
            assert_eq!(first["name"], "torso");
            assert_eq!(first["mass"].as_f64().unwrap(), g.nodes[0].mass);
            assert_eq!(first["inertia"].as_array().unwrap().len(), 3);
            assert_eq!(doc["incidence"]["rows"], counts.0);
            assert_eq!(doc["incidence"]["columns"], counts.1);
            let entries = doc["incidence"]["entries"].as_array().unwrap();
            assert_eq!(entries.len(), 2 * counts.1);
            assert_eq!(entries[0], serde_json::json!([0, 0, 1.0]));
            assert_eq!(entries[1], serde_json::json!([1, 0, -1.0]));
        }
        let table = tables(&graph("hopper"));
        assert!(table.contains("torso -> thigh") && table.contains("actuator edges"));
    }

    /// Forests, edges from the world, masks and weld edges left the three families' JSON byte
    /// for byte as it was (SHA-256 of `graph --json` before they existed, commit bdae2c1),
    /// except HalfCheetah's since the inertia eigen-decomposition is nalgebra's (commit
    /// 43a68cf): its torso's principal inertias moved by at most 6e-16 relative.
    #[test]
    fn canonical_json_is_unchanged() {
        use sha2::{Digest, Sha256};
        for (name, sha) in [
            (
                "hopper",
                "adb80d2c03927404d366e758569abf83431fb91900b1c208793160d11f290ce0",
            ),
            (
                "walker2d",
                "a054147c3584f595b886b1e622f25f66a9653839007f22b9e021a1c8bc9808c2",
            ),
            (
                "half_cheetah",
                "05362553a0d370f5108ad98254a285afa2de82faa610df995c61680ee89a5fba",
            ),
        ] {
            let text = json(&graph(name), false).unwrap();
            let got: String = Sha256::digest(text.as_bytes())
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            assert_eq!(got, sha, "{name}");
        }
    }

    /// A forest with an edge from the world: `roots`, root joints' `node`, `parent: null`,
    /// and with `--mask` the masks beside the rows.
    #[test]
    fn forest_json_names_its_roots_and_masks() {
        let g = MorphologyGraph::from_mjcf_str(
            "<mujoco><worldbody><body name=\"arm\"><joint name=\"j\"/><geom size=\"0.1\"/></body>\
             <body name=\"target\"><joint name=\"tx\" type=\"slide\"/><geom size=\"0.1\"/></body>\
             </worldbody><actuator><motor joint=\"j\"/></actuator></mujoco>",
        )
        .unwrap();
        let doc: serde_json::Value = serde_json::from_str(&json(&g, true).unwrap()).unwrap();
        assert_eq!(doc["roots"], serde_json::json!([0, 1]));
        assert_eq!(doc["root_joints"][0]["node"], 1);
        assert_eq!(doc["root_joints"][0]["name"], "tx");
        assert!(doc["joint_edges"][0]["parent"].is_null());
        assert_eq!(
            doc["incidence"]["entries"],
            serde_json::json!([[0, 0, -1.0]])
        );
        let mask = doc["edge_static"]["mask"][0].as_array().unwrap();
        assert_eq!(mask.len(), EDGE_STATIC_NAMES.len());
        assert_eq!(
            doc["node_static"]["mask"][0][11], 0,
            "a sphere has one size"
        );
        let plain: serde_json::Value = serde_json::from_str(&json(&g, false).unwrap()).unwrap();
        assert!(plain["edge_static"].get("mask").is_none());
        assert!(tables(&g).contains("world -> arm"));
    }

    /// The JSON carried a dense N × E incidence matrix: 182 MB for 4,000 sibling bodies,
    /// 1.9 GB for 10,000. Sparse, its size is linear in the model.
    #[test]
    fn regression_json_size_is_linear_in_the_number_of_bodies() {
        let siblings = |n: usize| {
            let mut text =
                String::from("<mujoco><worldbody><body name=\"root\"><geom size=\"0.1\"/>");
            for i in 0..n {
                text.push_str(&format!(
                    "<body name=\"b{i}\"><joint name=\"j{i}\"/><geom size=\"0.1\"/></body>"
                ));
            }
            text.push_str("</body></worldbody></mujoco>");
            json(&MorphologyGraph::from_mjcf_str(&text).unwrap(), false)
                .unwrap()
                .len()
        };
        let (small, large) = (siblings(200), siblings(400));
        // Twice the bodies, at most a little over twice the bytes (dense: four times).
        assert!(large < small * 21 / 10, "{small} -> {large} bytes");
    }
}
