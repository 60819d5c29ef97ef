//! The within-family topology extension on real physics: Swimmer with one more segment
//! (graphop-mjcf's `append_link`) compiles in MuJoCo 2.2.2, its morphology graph is MuJoCo's
//! (one more node, joint edge and actuator edge; masses and inertias within 1e-9), and it
//! swims as a gymnasium Swimmer-v5 task with one more action and two more observations.

use std::path::Path;

use graphop_mjcf::{Mjcf, append_link};
use graphop_morph::MorphologyGraph;
use graphop_sim::{Env, EnvConfig, LocomotionEnv, Model, Task};

fn swimmer() -> Mjcf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/models/swimmer.xml");
    Mjcf::parse_file(&path).unwrap()
}

fn relative_close(got: f64, want: f64) -> bool {
    (got - want).abs() <= 1e-9 * want.abs()
}

#[test]
fn a_four_segment_swimmer_is_mujocos_graph() {
    let canonical = swimmer();
    let extended = append_link(&canonical, "back", "back2").unwrap();
    let text = extended.to_mjcf_string();
    let graph = MorphologyGraph::from_mjcf_str(&text).unwrap();
    let base = MorphologyGraph::from_mjcf(&canonical).unwrap();
    assert_eq!(
        (
            graph.nodes.len(),
            graph.joint_edges.len(),
            graph.actuator_edges.len()
        ),
        (
            base.nodes.len() + 1,
            base.joint_edges.len() + 1,
            base.actuator_edges.len() + 1
        )
    );
    let model = Model::from_xml_str(&text).unwrap();
    assert_eq!(model.nbody(), graph.nodes.len() + 1);
    for (i, node) in graph.nodes.iter().enumerate() {
        let mass = model.body_mass()[i + 1];
        assert!(
            relative_close(node.mass, mass),
            "{}: {} vs {mass}",
            node.name,
            node.mass
        );
        for k in 0..3 {
            let want = model.body_inertia()[i + 1][k];
            assert!(
                relative_close(node.inertia[k], want),
                "{}: inertia {k}",
                node.name
            );
        }
    }
    let (back, back2) = (&graph.nodes[2], &graph.nodes[3]);
    assert_eq!((back2.name.as_str(), back2.parent), ("back2", Some(2)));
    assert_eq!(back2.mass, back.mass);
}

#[test]
fn a_four_segment_swimmer_swims() {
    let text = append_link(&swimmer(), "back", "back2")
        .unwrap()
        .to_mjcf_string();
    let config = EnvConfig {
        reset_noise: false,
        ..EnvConfig::gymnasium(Task::Swimmer)
    };
    let mut env = LocomotionEnv::from_mjcf(Task::Swimmer, &text, config).unwrap();
    let mut three = LocomotionEnv::from_mjcf(
        Task::Swimmer,
        &swimmer().to_mjcf_string(),
        EnvConfig {
            reset_noise: false,
            ..EnvConfig::gymnasium(Task::Swimmer)
        },
    )
    .unwrap();
    assert_eq!((env.action_dim(), three.action_dim()), (3, 2));
    let obs = env.reset(0);
    assert_eq!(obs.vector.len(), three.reset(0).vector.len() + 2);
    // A travelling wave of the joints: the swimmer moves forward, as the canonical one does.
    let mut x = 0.0;
    for t in 0..300 {
        let phase = t as f64 * 0.2;
        let action: Vec<f64> = (0..3).map(|j| (phase - j as f64).sin()).collect();
        let step = env.step(&action).unwrap();
        assert!(!step.diverged && step.observation.vector.iter().all(|v| v.is_finite()));
        x = env.data().qpos()[0];
    }
    eprintln!("four-segment swimmer: x = {x:.3} after 300 steps");
    assert!(
        x.abs() > 0.05,
        "the four-segment swimmer did not move: x = {x}"
    );
}
