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

/// `got == k · want` to 1e-12 relative (exact zero stays zero).
fn scaled(got: f64, want: f64, k: f64) -> bool {
    (got - k * want).abs() <= 1e-12 * (k * want).abs()
}

#[test]
fn each_edit_shows_up_in_the_compiled_model_and_only_where_it_should() {
    for name in MODELS {
        let base = canonical(name);
        let graph = MorphologyGraph::from_mjcf(&base).expect("graph");
        let limbs = limbs(&graph);
        let limbs: Vec<&str> = limbs.iter().map(String::as_str).collect();
        let distal = *limbs.last().expect("a limb");
        let compile = |edits: &[Edit]| {
            let edited = apply(&base, edits).expect("edit applies");
            Model::from_xml_str(&edited.to_mjcf_string()).expect("compiles")
        };
        let m0 = compile(&[]);
        let (k_mass, k_damp, k_gear, k_len) = (1.25, 1.5, 0.8, 1.1);

        let m = compile(&[Edit::new(Quantity::TorsoMass, &[], k_mass)]);
        for b in 1..m0.nbody() {
            let k = if b == 1 { k_mass } else { 1.0 };
            assert!(
                scaled(m.body_mass()[b], m0.body_mass()[b], k),
                "{name}: torso mass edit, body {b}"
            );
        }

        let m = compile(&[Edit::new(Quantity::JointDamping, &limbs, k_damp)]);
        assert!(
            m0.dof_damping()[3..].iter().any(|&d| d > 0.0),
            "{name}: damped limbs"
        );
        for (dof, (&got, &want)) in m.dof_damping().iter().zip(m0.dof_damping()).enumerate() {
            // dofs 0..3 are the root's rootx, rootz, rooty: never edited.
            let k = if dof < 3 { 1.0 } else { k_damp };
            assert!(
                scaled(got, want, k),
                "{name}: damping of dof {dof}: {got} vs {want}"
            );
        }

        let m = compile(&[Edit::new(Quantity::ActuatorGear, &limbs, k_gear)]);
        assert_eq!(m.nu(), m0.nu());
        for a in 0..m0.nu() {
            let (got, want) = (m.actuator_gear()[a][0], m0.actuator_gear()[a][0]);
            assert!(scaled(got, want, k_gear), "{name}: gear of actuator {a}");
        }

        let m = compile(&[Edit::new(Quantity::LinkLength, &[distal], k_len)]);
        let distal_body = (1..m0.nbody())
            .find(|&b| m0.body_name(b) == Some(distal))
            .expect("distal body");
        let mut changed = 0;
        for g in 0..m0.ngeom() {
            let (got, want) = (m.geom_size()[g], m0.geom_size()[g]);
            if m0.geom_bodyid()[g] as usize == distal_body {
                assert_ne!(got, want, "{name}: geom {g} of the edited link");
                changed += 1;
            } else {
                assert_eq!(got, want, "{name}: geom {g} of another body");
            }
        }
        assert!(changed > 0, "{name}: the edited link has geoms");
    }
}

/// A forest with a `<freejoint>` body, an actuated root slider (an edge from the world) and
/// two hinges between one body pair: graph, MuJoCo and the dynamic-feature layout agree.
#[test]
fn forest_world_edge_and_freejoint_agree_with_mujoco() {
    let text = r#"<mujoco><default><joint damping="2"/></default><worldbody>
        <body name="cart"><joint name="slider" type="slide" axis="1 0 0"/><geom size="0.1"/>
          <body name="pole" pos="0 0 0.5"><joint name="hx" axis="1 0 0"/><joint name="hy" axis="0 1 0"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.6" size="0.05"/></body></body>
        <body name="ball" pos="1 0 0"><freejoint name="free"/><geom size="0.1"/></body>
      </worldbody><actuator><motor joint="slider"/><motor joint="hy"/></actuator></mujoco>"#;
    let graph = MorphologyGraph::from_mjcf_str(text).expect("graph");
    let model = Model::from_xml_str(text).expect("MuJoCo compiles it");
    assert_eq!(model.njnt(), 4);
    assert_eq!(
        model.dof_damping()[3..],
        [0.0; 6],
        "a freejoint takes no default class"
    );
    assert_eq!(graph.roots, [0, 2]);
    assert_eq!(graph.root_joints.len(), 1);
    assert_eq!(graph.root_joints[0].joint_id, 3);
    let layout = graphop_sim::FeatureLayout::new(&model).expect("layout");
    let ours: Vec<(usize, usize)> = graph
        .joint_edges
        .iter()
        .map(|e| (e.parent.map_or(0, |p| p + 1), e.child + 1))
        .collect();
    let sim: Vec<(usize, usize)> = layout
        .edges()
        .iter()
        .map(|e| (e.parent_body, e.child_body))
        .collect();
    assert_eq!(ours, [(0, 1), (1, 2), (1, 2)]);
    assert_eq!(ours, sim);
    assert_eq!(layout.edges()[0].actuator, Some(0));
}
