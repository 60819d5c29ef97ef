//! Helpers shared by the unit tests: a seeded Hopper-shaped batch.

use crate::config::WmConfig;
use crate::graph_input::{DynamicInput, FamilyTopology, PackedTopology, StaticInput};
use crate::loss::{TrainingBatch, TrainingPairs};
use crate::world_model::MorphologyBatch;
use graphop_tensor::{Tape, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Host tensors of one packed batch.
pub(crate) struct HostBatch {
    pub topo: FamilyTopology,
    pub graphs: usize,
    pub node_x: Tensor,
    pub edge_x: Tensor,
    pub node_p: Tensor,
    pub edge_p: Tensor,
}

pub(crate) fn uniform(rows: usize, cols: usize, seed: u64) -> Tensor {
    Tensor::uniform(rows, cols, -1.0, 1.0, &mut ChaCha8Rng::seed_from_u64(seed))
}

impl HostBatch {
    /// `graphs` Hopper graphs with uniform random features from `seed`.
    pub fn hopper(cfg: &WmConfig, graphs: usize, seed: u64) -> Self {
        let topo = FamilyTopology::hopper();
        let (n, e) = (topo.n_nodes(), topo.n_joints());
        Self {
            node_x: uniform(graphs * n, cfg.dims.node_dynamic, seed),
            edge_x: uniform(graphs * e, 3, seed + 1),
            node_p: uniform(graphs * n, cfg.dims.node_static, seed + 2),
            edge_p: uniform(graphs * e, cfg.dims.edge_static, seed + 3),
            topo,
            graphs,
        }
    }

    /// Registers the batch on `tape`.
    pub fn register(
        &self,
        tape: &mut Tape<'_>,
        cfg: &WmConfig,
    ) -> (PackedTopology, DynamicInput, StaticInput) {
        let topo =
            PackedTopology::register(tape, &self.topo, self.graphs, cfg.dims.body_types).unwrap();
        let nx = tape.constant(&self.node_x);
        let ex = tape.constant(&self.edge_x);
        let np = tape.constant(&self.node_p);
        let ep = tape.constant(&self.edge_p);
        let dynamic = DynamicInput::new(topo, nx, ex, cfg.dims.node_dynamic).unwrap();
        let statics =
            StaticInput::new(topo, np, ep, cfg.dims.node_static, cfg.dims.edge_static).unwrap();
        (topo, dynamic, statics)
    }
}

/// A random training batch of `graphs` Hopper segments of horizon `h`.
pub(crate) fn training_batch(cfg: &WmConfig, graphs: usize, h: usize, seed: u64) -> TrainingBatch {
    let topo = FamilyTopology::hopper();
    let (n, e, a) = (topo.n_nodes(), topo.n_joints(), topo.n_actuators());
    let od = cfg.observation_dim(e);
    let morphology = MorphologyBatch::new(
        topo,
        graphs,
        uniform(graphs * n, cfg.dims.node_static, seed),
        uniform(graphs * e, cfg.dims.edge_static, seed + 1),
    )
    .unwrap();
    let s = |k: u64| seed.wrapping_mul(31).wrapping_add(k);
    TrainingBatch {
        morphology,
        node_features: (0..=h)
            .map(|k| uniform(graphs * n, cfg.dims.node_dynamic, s(10 + k as u64)))
            .collect(),
        joint_state: (0..=h)
            .map(|k| uniform(graphs * e, 2, s(30 + k as u64)))
            .collect(),
        actions: (0..h)
            .map(|k| uniform(graphs * a, 1, s(50 + k as u64)))
            .collect(),
        rewards: (0..h)
            .map(|k| uniform(graphs, 1, s(70 + k as u64)))
            .collect(),
        terminated: (0..h)
            .map(|k| {
                Tensor::from_vec(
                    graphs,
                    1,
                    (0..graphs)
                        .map(|g| ((g + k) % 5 == 0) as u8 as f32)
                        .collect(),
                )
                .unwrap()
            })
            .collect(),
        observations: (0..=h)
            .map(|k| uniform(graphs, od, s(90 + k as u64)))
            .collect(),
    }
}

/// A deterministic random [`graphop_morph::SegmentSource`] over two Hopper-shaped
/// morphologies with graphop-morph's feature widths; `poison` makes every reward NaN.
pub(crate) struct SyntheticSource {
    pub statics: Vec<graphop_morph::StaticGraph>,
    pub poison: bool,
}

impl SyntheticSource {
    pub fn new() -> Self {
        use graphop_morph::{EDGE_STATIC_DIM, NODE_STATIC_DIM, StaticGraph, Topology};
        let topo = Topology::new(
            4,
            vec![(0, 1), (1, 2), (2, 3)],
            vec![0, 1, 2],
            0,
            vec![0, 1, 2, 3],
            4,
        )
        .unwrap();
        let statics = (0..2)
            .map(|k| {
                StaticGraph::new(
                    topo.clone(),
                    uniform(4, NODE_STATIC_DIM, k).into_vec(),
                    uniform(3, EDGE_STATIC_DIM, k + 9).into_vec(),
                )
                .unwrap()
            })
            .collect();
        Self {
            statics,
            poison: false,
        }
    }

    fn segments(&self, seed: u64, b: usize, h: usize, shift: usize) -> graphop_morph::SegmentBatch {
        use graphop_morph::{NODE_DYNAMIC_DIM, Segment};
        let segs: Vec<Segment> = (0..b)
            .map(|i| {
                let s = seed.wrapping_add(1000 * i as u64);
                Segment {
                    graph: (i + shift) % 2,
                    node_features: uniform(1, (h + 1) * 4 * NODE_DYNAMIC_DIM, s).into_vec(),
                    edge_state: uniform(1, (h + 1) * 6, s + 1).into_vec(),
                    actions: uniform(1, h * 3, s + 2).into_vec(),
                    rewards: if self.poison {
                        vec![f32::NAN; h]
                    } else {
                        uniform(1, h, s + 3).into_vec()
                    },
                    terminated: vec![false; h],
                    healthy: vec![true; h + 1],
                    observations: uniform(1, (h + 1) * 11, s + 4).into_vec(),
                }
            })
            .collect();
        graphop_morph::SegmentBatch::from_segments(self.statics.clone(), &segs, h, 11).unwrap()
    }
}

impl graphop_morph::SegmentSource for SyntheticSource {
    type Error = std::convert::Infallible;

    fn next_batch(
        &mut self,
        seed: u64,
        batch_size: usize,
        horizon: usize,
    ) -> Result<graphop_morph::SegmentBatch, Self::Error> {
        Ok(self.segments(seed, batch_size, horizon, 0))
    }

    fn next_paired_batch(
        &mut self,
        seed: u64,
        batch_size: usize,
    ) -> Result<Option<graphop_morph::PairedSegmentBatch>, Self::Error> {
        // Both sides draw the same edge states and actions: aligned at every step.
        let horizon = 1;
        Ok(Some(graphop_morph::PairedSegmentBatch {
            first: self.segments(seed, batch_size, horizon, 0),
            second: self.segments(seed, batch_size, horizon, 1),
        }))
    }
}

/// `g` random pairs of horizon `h`: two Hopper batches (seeds 40, 41) sharing their actions
/// and their start joint state (the aligned pose).
pub(crate) fn training_pairs(cfg: &WmConfig, g: usize, h: usize) -> TrainingPairs {
    let first = training_batch(cfg, g, h, 40);
    let mut second = training_batch(cfg, g, h, 41);
    second.actions = first.actions.clone();
    second.joint_state[0] = first.joint_state[0].clone();
    TrainingPairs { first, second }
}
