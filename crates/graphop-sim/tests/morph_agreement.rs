//! MuJoCo's compiled body masses and inertias equal graphop-morph's computed ones, on the
//! canonical models and on edited variants (issue: the graph's static attributes must be
//! what the simulator simulates).

use graphop_mjcf::{Edit, Mjcf, Quantity, apply};
use graphop_morph::MorphologyGraph;
use graphop_sim::Model;

const MODELS: [&str; 3] = ["hopper", "walker2d", "half_cheetah"];

fn canonical(name: &str) -> Mjcf {
    let path = format!(
        "{}/../../data/models/{name}.xml",
        env!("CARGO_MANIFEST_DIR")
    );
    Mjcf::parse_file(std::path::Path::new(&path)).expect("canonical model parses")
}

/// Every non-world body of `model` in MuJoCo order, with all limb bodies listed by name.
fn limbs(graph: &MorphologyGraph) -> Vec<String> {
    graph.nodes.iter().skip(1).map(|n| n.name.clone()).collect()
}

fn assert_agree(label: &str, mjcf: &Mjcf) {
    let text = mjcf.to_mjcf_string();
    let graph = MorphologyGraph::from_mjcf(mjcf).expect("graph");
    let model = Model::from_xml_str(&text).expect("MuJoCo compiles the written model");
    assert_eq!(model.nbody(), graph.nodes.len() + 1, "{label}: body count");
    for (i, node) in graph.nodes.iter().enumerate() {
        let body = i + 1; // MuJoCo's body 0 is the world
        assert_eq!(
            model.body_name(body),
            Some(node.name.as_str()),
            "{label}: body order"
        );
        let mass = model.body_mass()[body];
        assert!(
            (node.mass - mass).abs() <= 1e-9 * mass,
            "{label}/{}: mass {} vs MuJoCo {mass}",
            node.name,
            node.mass
        );
        for k in 0..3 {
            let inertia = model.body_inertia()[body][k];
            assert!(
                (node.inertia[k] - inertia).abs() <= 1e-9 * inertia,
                "{label}/{}: inertia[{k}] {} vs MuJoCo {inertia}",
                node.name,
                node.inertia[k]
            );
        }
    }
}

#[test]
fn canonical_models_agree_with_mujoco() {
    for name in MODELS {
        assert_agree(name, &canonical(name));
    }
}

#[test]
fn edited_variants_agree_with_mujoco() {
    for name in MODELS {
        let base = canonical(name);
        let graph = MorphologyGraph::from_mjcf(&base).expect("graph");
        let limbs = limbs(&graph);
        let limbs: Vec<&str> = limbs.iter().map(String::as_str).collect();
        let distal = *limbs.last().expect("a limb");
        for (label, edits) in [
            (
                "long limbs",
                vec![Edit::new(Quantity::LinkLength, &limbs, 1.2)],
            ),
            (
                "short distal",
                vec![Edit::new(Quantity::LinkLength, &[distal], 0.75)],
            ),
            (
                "heavy limbs",
                vec![Edit::new(Quantity::LinkMass, &limbs, 1.3)],
            ),
            (
                "light torso",
                vec![Edit::new(Quantity::TorsoMass, &[], 0.7)],
            ),
            (
                "length and mass",
                vec![
                    Edit::new(Quantity::LinkLength, &limbs, 0.85),
                    Edit::new(Quantity::LinkMass, &limbs, 1.15),
                    Edit::new(Quantity::TorsoMass, &[], 1.25),
                ],
            ),
        ] {
            let edited = apply(&base, &edits).expect("edit applies");
            assert_agree(&format!("{name} {label}"), &edited);
        }
    }
}
