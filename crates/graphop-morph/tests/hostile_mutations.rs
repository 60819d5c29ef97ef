//! A seeded mutation harness over the canonical models (`data/models/`), as a hostile user
//! would try them (issue #20): byte edits, hostile attribute values, deep nesting.
//!
//! Every mutated model goes through what `cargo xtask graph --json` does — parse, resolve,
//! compiled masses, the morphology graph, its JSON — and, when it succeeds, through every
//! morphology edit and the writer. Asserted for each case: no panic (a stack overflow would
//! abort the test binary), every failure is an error with a location, and every success
//! has finite numbers only (JSON `null` only where a field is optional).
//!
//! The run is deterministic (a fixed ChaCha seed) and bounded: `GRAPHOP_FUZZ_CASES` cases
//! (default 3,000, about 2 s in a debug build); set it higher for a longer campaign.

use graphop_mjcf::{Edit, Mjcf, MjcfError, Quantity, apply};
use graphop_morph::{MorphError, MorphologyGraph};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use serde_json::Value;

const MODELS: [&str; 3] = ["hopper", "walker2d", "half_cheetah"];

fn canonical(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/models")
        .join(format!("{name}.xml"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Attribute values a hostile user puts in place of a model's own.
const HOSTILE_VALUES: [&str; 18] = [
    "1e200 0.2",
    "-5.0",
    "0",
    "0 0 0 0",
    "1e308",
    "-1e308 0 1e308",
    "nan",
    "1e-320",
    "-0.05 0.2",
    "1e300 1e300 1e300 1e300",
    "",
    "1 2 3 4 5 6 7",
    "-1e5",
    "1e200 0 0",
    "0 0 -1e308 0 0 1e308",
    "inf",
    "x",
    "1e30 1e30 1e30",
];

/// Text inserted at a random place.
const INSERTS: [&str; 14] = [
    "<",
    ">",
    "/>",
    "\"",
    "</body>",
    "<body>",
    "<geom/>",
    "<joint/>",
    "<include file=\"a.xml\"/>",
    "&#0;",
    "<default class=\"main\"/>",
    "<body><joint/><geom size=\"1e200\"/></body>",
    "<motor joint=\"nope\"/>",
    "\u{feff}",
];

#[derive(Debug, Clone)]
enum Mutation {
    Delete(usize, usize),
    Insert(usize, &'static str),
    Duplicate(usize, usize),
    /// Replace the value of the k-th attribute (mod their count).
    Value(usize, &'static str),
    /// `depth` nested `<tag>`s (opened and closed) at a position.
    Nest(usize, usize, &'static str),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    // Weighted towards edits that keep the XML well-formed, so that many cases get past
    // the reader into resolution, the graph and the edits.
    prop_oneof![
        1 => (any::<usize>(), 1usize..40).prop_map(|(a, n)| Mutation::Delete(a, n)),
        1 => (any::<usize>(), prop::sample::select(&INSERTS[..]))
            .prop_map(|(a, s)| Mutation::Insert(a, s)),
        2 => (any::<usize>(), 1usize..200).prop_map(|(a, n)| Mutation::Duplicate(a, n)),
        5 => (any::<usize>(), prop::sample::select(&HOSTILE_VALUES[..]))
            .prop_map(|(k, v)| Mutation::Value(k, v)),
        2 => (
            any::<usize>(),
            1usize..300,
            prop::sample::select(&["body", "default", "x"][..])
        )
            .prop_map(|(a, d, t)| Mutation::Nest(a, d, t)),
    ]
}

fn boundary(text: &str, i: usize) -> usize {
    let mut i = i % (text.len() + 1);
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn apply_mutation(text: &str, m: &Mutation) -> String {
    match *m {
        Mutation::Delete(a, n) => {
            let a = boundary(text, a);
            let b = boundary(text, (a + n).min(text.len())).max(a);
            format!("{}{}", &text[..a], &text[b..])
        }
        Mutation::Insert(a, s) => {
            let a = boundary(text, a);
            format!("{}{s}{}", &text[..a], &text[a..])
        }
        Mutation::Duplicate(a, n) => {
            let a = boundary(text, a);
            let b = boundary(text, (a + n).min(text.len())).max(a);
            format!("{}{}{}", &text[..b], &text[a..b], &text[b..])
        }
        Mutation::Value(k, v) => {
            let starts: Vec<usize> = text.match_indices("=\"").map(|(i, _)| i + 2).collect();
            if starts.is_empty() {
                return text.to_string();
            }
            let start = starts[k % starts.len()];
            let end = text[start..].find('"').map_or(text.len(), |e| start + e);
            format!("{}{v}{}", &text[..start], &text[end..])
        }
        Mutation::Nest(a, depth, tag) => {
            let a = boundary(text, a);
            let open = if tag == "default" {
                (0..depth)
                    .map(|i| format!("<default class=\"fz{i}\">"))
                    .collect::<String>()
            } else {
                format!("<{tag}>").repeat(depth)
            };
            let close = format!("</{tag}>").repeat(depth);
            format!("{}{open}{close}{}", &text[..a], &text[a..])
        }
    }
}

/// Whether an MJCF error points at a place in the model (file or string, line ≥ 1) or,
/// for an I/O error, names the file. Graph errors must point at a line too.
fn mjcf_located(e: &MjcfError) -> bool {
    let at = match e {
        MjcfError::Io { path, .. } => return !path.as_os_str().is_empty(),
        MjcfError::Xml { at, .. }
        | MjcfError::InvalidValue { at, .. }
        | MjcfError::Structure { at, .. }
        | MjcfError::DuplicateName { at, .. }
        | MjcfError::UnknownClass { at, .. }
        | MjcfError::MissingReference { at, .. }
        | MjcfError::Include { at, .. }
        | MjcfError::Limit { at, .. }
        | MjcfError::Unphysical { at, .. }
        | MjcfError::Unsupported { at, .. } => at,
        // Edit errors (`edit::apply`) name the quantity and body; parsing never raises them.
        MjcfError::InvalidFactor { .. }
        | MjcfError::UnknownBody { .. }
        | MjcfError::DuplicateBody { .. }
        | MjcfError::NoBodies { .. }
        | MjcfError::WrongBody { .. }
        | MjcfError::NothingToEdit { .. }
        | MjcfError::EditedNonFinite { .. }
        | MjcfError::UnsupportedGeom { .. } => return false,
    };
    at.line >= 1
}

fn graph_located(e: &MorphError) -> bool {
    match e {
        MorphError::Mjcf(inner) => mjcf_located(inner),
        MorphError::RootCount { at, .. }
        | MorphError::UnsupportedJoint { at, .. }
        | MorphError::UnsupportedActuator { at, .. }
        | MorphError::NonFinite { at, .. } => at.line >= 1,
        // Packing errors concern batches, which graph building never raises.
        MorphError::Shape { .. }
        | MorphError::Index { .. }
        | MorphError::Mismatch(_)
        | MorphError::NotATree(_) => false,
    }
}

/// JSON keys whose value may be `null` (optional fields); anywhere else a `null` is a
/// non-finite number that serde_json could not print.
const OPTIONAL: [&str; 6] = ["model", "parent", "geom", "actuator", "name", "joint_id"];

fn check_json(value: &Value, key: &str, trail: &str) -> Result<(), String> {
    match value {
        Value::Null if OPTIONAL.contains(&key) => Ok(()),
        Value::Null => Err(format!("null at {trail}")),
        Value::Number(n) if n.as_f64().is_some_and(f64::is_finite) => Ok(()),
        Value::Number(n) => Err(format!("non-finite {n} at {trail}")),
        Value::Array(items) => items
            .iter()
            .enumerate()
            .try_for_each(|(i, v)| check_json(v, key, &format!("{trail}[{i}]"))),
        Value::Object(map) => map
            .iter()
            .try_for_each(|(k, v)| check_json(v, k, &format!("{trail}.{k}"))),
        Value::Bool(_) | Value::String(_) => Ok(()),
    }
}

/// The graph's numbers, as `graph --json` prints them, are all finite.
fn check_graph(g: &MorphologyGraph) -> Result<(), String> {
    let value = serde_json::to_value(g).map_err(|e| e.to_string())?;
    check_json(&value, "", "graph")?;
    let statics = g.node_static().into_iter().flatten();
    let edges = g.edge_static().into_iter().flatten();
    if statics.chain(edges).all(f64::is_finite) {
        Ok(())
    } else {
        Err("non-finite static attribute".to_string())
    }
}

/// How far a case got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    /// Refused by the reader, with a location.
    ParseError,
    /// Read, refused by the graph builder, with a location.
    MorphError,
    /// A graph, checked finite, with its edits.
    Graph,
}

/// One case: `Err` describes a broken property.
fn run_case(text: &str) -> Result<Outcome, String> {
    let model = match Mjcf::parse_str(text) {
        Ok(m) => m,
        Err(e) if mjcf_located(&e) => return Ok(Outcome::ParseError),
        Err(e) => return Err(format!("parse error without a location: {e}")),
    };
    let graph = match MorphologyGraph::from_mjcf(&model) {
        Ok(g) => g,
        Err(e) if graph_located(&e) => return Ok(Outcome::MorphError),
        Err(e) => return Err(format!("graph error without a location: {e}")),
    };
    check_graph(&graph)?;
    let written = model.to_mjcf_string();
    match Mjcf::parse_str(&written) {
        Ok(again) if again == model => {}
        other => {
            return Err(format!(
                "written model does not read back: {:?}",
                other.err()
            ));
        }
    }
    let limbs: Vec<String> = graph.nodes[1..].iter().map(|n| n.name.clone()).collect();
    for quantity in Quantity::ALL {
        let bodies = if quantity == Quantity::TorsoMass {
            Vec::new()
        } else {
            limbs.clone()
        };
        let edit = Edit {
            quantity,
            bodies,
            factor: 1.3,
        };
        if let Ok(edited) = apply(&model, &[edit])
            && let Ok(g) = MorphologyGraph::from_mjcf(&edited)
        {
            check_graph(&g).map_err(|e| format!("after {}: {e}", quantity.name()))?;
        }
    }
    Ok(Outcome::Graph)
}

fn cases() -> u32 {
    std::env::var("GRAPHOP_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3000)
}

#[test]
fn mutated_canonical_models_fail_with_a_location_or_give_finite_graphs() {
    let config = Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    };
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[20; 32]);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let strategy = (0usize..3, prop::collection::vec(mutation(), 1..3));
    let texts: Vec<String> = MODELS.iter().map(|m| canonical(m)).collect();
    let counts = std::cell::RefCell::new([0usize; 3]);
    let result = runner.run(&strategy, |(which, mutations)| {
        let mut text = texts[which].clone();
        for m in &mutations {
            text = apply_mutation(&text, m);
        }
        let outcome = run_case(&text).map_err(TestCaseError::fail)?;
        counts.borrow_mut()[outcome as usize] += 1;
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let [parse, graph, ok] = counts.into_inner();
    eprintln!("{parse} parse errors, {graph} graph errors, {ok} graphs");
    // The harness must reach the reader's errors and the graph often, or it checks nothing.
    let total = parse + graph + ok;
    assert!(
        ok * 10 >= total && parse * 10 >= total,
        "{parse}/{graph}/{ok}"
    );
}

// The reproducers of issue #20 that reach the graph, each through the harness's own checks.

#[test]
fn regression_huge_geom_size_gives_a_located_error_not_null() {
    let text =
        canonical("hopper").replace("size=\"0.05 0.19999999999999996\"", "size=\"1e200 0.2\"");
    assert_ne!(text, canonical("hopper"));
    match MorphologyGraph::from_mjcf_str(&text) {
        Err(e) => assert!(graph_located(&e) && e.to_string().contains("size"), "{e}"),
        Ok(g) => panic!("accepted, JSON check: {:?}", check_graph(&g)),
    }
}

#[test]
fn regression_deep_nesting_in_a_canonical_model_is_a_located_error() {
    for tag in ["body", "default", "x"] {
        let m = Mutation::Nest(
            canonical("walker2d").find("<worldbody>").unwrap(),
            5_000,
            tag,
        );
        let text = apply_mutation(&canonical("walker2d"), &m);
        match Mjcf::parse_str(&text) {
            Err(e @ MjcfError::Limit { .. }) => assert!(mjcf_located(&e), "{e}"),
            other => panic!("{tag}: unexpected {:?}", other.err()),
        }
    }
}

#[test]
fn regression_negative_mass_in_a_canonical_model_is_refused() {
    let text =
        canonical("hopper").replace("name=\"torso_geom\"", "name=\"torso_geom\" mass=\"-5.0\"");
    match MorphologyGraph::from_mjcf_str(&text) {
        Err(e) => assert!(graph_located(&e) && e.to_string().contains("mass"), "{e}"),
        Ok(g) => panic!("accepted torso mass {}", g.nodes[0].mass),
    }
}
