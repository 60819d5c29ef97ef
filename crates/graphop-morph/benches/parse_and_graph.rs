//! Criterion bench `parse_and_graph`: for each canonical model (Hopper, Walker2d,
//! HalfCheetah), the cost of parsing the MJCF text, resolving defaults and computing the
//! MuJoCo mass properties, building the morphology graph, the whole text → graph path, one
//! set of benchmark edits, and writing the model back. Throughput is MJCF bytes per second.

use std::hint::black_box;
use std::path::Path;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use graphop_mjcf::{Edit, Mjcf, Quantity, apply, body_mass_properties};
use graphop_morph::{MorphologyGraph, StaticGraph};

const MODELS: [&str; 3] = ["hopper", "walker2d", "half_cheetah"];

fn read(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/models")
        .join(format!("{name}.xml"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A composition-split style edit set: every limb longer, the distal links heavier, torso
/// lighter, damping and gear changed.
fn edits(model: &Mjcf) -> Vec<Edit> {
    let resolved = model.resolve().expect("canonical model resolves");
    let limbs: Vec<String> = resolved
        .bodies
        .iter()
        .filter(|b| b.parent.is_some())
        .filter_map(|b| b.name.clone())
        .collect();
    let distal: Vec<String> = resolved
        .bodies
        .iter()
        .enumerate()
        .filter(|(i, _)| resolved.children(*i).next().is_none())
        .filter_map(|(_, b)| b.name.clone())
        .collect();
    vec![
        Edit {
            quantity: Quantity::LinkLength,
            bodies: limbs.clone(),
            factor: 1.15,
        },
        Edit {
            quantity: Quantity::LinkMass,
            bodies: distal,
            factor: 1.35,
        },
        Edit {
            quantity: Quantity::TorsoMass,
            bodies: Vec::new(),
            factor: 0.75,
        },
        Edit {
            quantity: Quantity::JointDamping,
            bodies: limbs.clone(),
            factor: 1.4,
        },
        Edit {
            quantity: Quantity::ActuatorGear,
            bodies: limbs,
            factor: 0.7,
        },
    ]
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("parse_and_graph");
    for name in MODELS {
        let text = read(name);
        let model = Mjcf::parse_str(&text).expect("canonical model parses");
        let edits = edits(&model);
        group.throughput(Throughput::Bytes(text.len() as u64));
        group.bench_with_input(BenchmarkId::new("parse", name), &text, |b, t| {
            b.iter(|| Mjcf::parse_str(black_box(t)).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("resolve_mass", name), &model, |b, m| {
            b.iter(|| body_mass_properties(&black_box(m).resolve().unwrap()).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("graph", name), &model, |b, m| {
            b.iter(|| MorphologyGraph::from_mjcf(black_box(m)).unwrap())
        });
        group.bench_with_input(
            BenchmarkId::new("text_to_static_graph", name),
            &text,
            |b, t| {
                b.iter(|| {
                    StaticGraph::of(&MorphologyGraph::from_mjcf_str(black_box(t)).unwrap()).unwrap()
                })
            },
        );
        group.bench_with_input(BenchmarkId::new("edit", name), &model, |b, m| {
            b.iter(|| apply(black_box(m), &edits).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("write", name), &model, |b, m| {
            b.iter(|| black_box(m).to_mjcf_string())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
