//! Packed graph processing (Section 4.1): batches of graphs and of training segments.

use crate::error::MorphError;
use crate::graph::MorphologyGraph;
use crate::schema::{EDGE_DYNAMIC_DIM, EDGE_STATIC_DIM, NODE_DYNAMIC_DIM, NODE_STATIC_DIM};

fn check_len(what: &str, got: usize, expected: usize) -> Result<(), MorphError> {
    if got == expected {
        Ok(())
    } else {
        Err(MorphError::Shape {
            what: what.to_string(),
            expected,
            got,
        })
    }
}

fn check_index(what: &str, index: usize, bound: usize) -> Result<(), MorphError> {
    if index < bound {
        Ok(())
    } else {
        Err(MorphError::Index {
            what: what.to_string(),
            index,
            bound,
        })
    }
}

/// The topology of one graph: nodes, joint edges (welds among them), actuator edges and
/// body types.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topology {
    num_nodes: usize,
    edges: Vec<(usize, usize)>,
    welds: Vec<usize>,
    actuator_edges: Vec<usize>,
    root: usize,
    node_type: Vec<usize>,
    num_types: usize,
}

impl Topology {
    /// A topology; `edges` are (parent, child) node pairs, `actuator_edges` the joint edge
    /// of each actuator, `node_type` the body type of each node (< `num_types`).
    pub fn new(
        num_nodes: usize,
        edges: Vec<(usize, usize)>,
        actuator_edges: Vec<usize>,
        root: usize,
        node_type: Vec<usize>,
        num_types: usize,
    ) -> Result<Self, MorphError> {
        check_index("root", root, num_nodes)?;
        for &(p, c) in &edges {
            check_index("edge parent", p, num_nodes)?;
            check_index("edge child", c, num_nodes)?;
        }
        for &e in &actuator_edges {
            check_index("actuator edge", e, edges.len())?;
        }
        check_len("node_type", node_type.len(), num_nodes)?;
        for &t in &node_type {
            check_index("node type", t, num_types)?;
        }
        Ok(Self {
            num_nodes,
            edges,
            welds: Vec::new(),
            actuator_edges,
            root,
            node_type,
            num_types,
        })
    }

    /// The same topology with the edges `welds` (ascending, unactuated) marked as welds:
    /// edges without a degree of freedom ([`crate::EdgeKind::Weld`]).
    pub fn with_welds(mut self, welds: Vec<usize>) -> Result<Self, MorphError> {
        for (k, &e) in welds.iter().enumerate() {
            check_index("weld edge", e, self.edges.len())?;
            if k > 0 && welds[k - 1] >= e {
                return Err(MorphError::Mismatch(format!(
                    "weld edges must ascend, got {} then {e}",
                    welds[k - 1]
                )));
            }
            if self.actuator_edges.contains(&e) {
                return Err(MorphError::Mismatch(format!(
                    "weld edge {e} is driven by an actuator"
                )));
            }
        }
        self.welds = welds;
        Ok(self)
    }

    /// The same topology over `num_types` body types: a body whose type is `num_types` or
    /// more takes the last type, `num_types − 1`. A chain grown by the topology extension
    /// keeps its family's type width this way, each appended link typed as the last link it
    /// copies. Errors when `num_types` is 0.
    pub fn with_types_capped(mut self, num_types: usize) -> Result<Self, MorphError> {
        if num_types == 0 {
            return Err(MorphError::Mismatch(
                "a topology needs at least one body type".into(),
            ));
        }
        for t in &mut self.node_type {
            *t = (*t).min(num_types - 1);
        }
        self.num_types = num_types;
        Ok(self)
    }

    /// The topology of a morphology graph; refused when the graph is a forest (several
    /// bodies on the world) or has a joint edge from the world.
    pub fn of(graph: &MorphologyGraph) -> Result<Self, MorphError> {
        if graph.roots.len() != 1 {
            let names: Vec<&str> = graph
                .roots
                .iter()
                .map(|&r| graph.nodes[r].name.as_str())
                .collect();
            return Err(MorphError::NotATree(format!(
                "{} bodies are attached to the world ({})",
                names.len(),
                names.join(", ")
            )));
        }
        let mut edges = Vec::with_capacity(graph.joint_edges.len());
        for e in &graph.joint_edges {
            let Some(parent) = e.parent else {
                return Err(MorphError::NotATree(format!(
                    "joint `{}` is an actuated joint of the root body, an edge from the world",
                    e.name
                )));
            };
            edges.push((parent, e.child));
        }
        Ok(Self {
            num_nodes: graph.nodes.len(),
            edges,
            welds: (graph.joint_edges.iter().enumerate())
                .filter(|(_, e)| !e.kind.has_dof())
                .map(|(k, _)| k)
                .collect(),
            actuator_edges: graph.actuator_edges.iter().map(|a| a.joint_edge).collect(),
            root: graph.root,
            node_type: graph.nodes.iter().map(|n| n.body_type).collect(),
            num_types: graph.num_body_types,
        })
    }

    /// Number of nodes N.
    pub fn num_nodes(&self) -> usize {
        self.num_nodes
    }
    /// Joint edges as (parent, child).
    pub fn edges(&self) -> &[(usize, usize)] {
        &self.edges
    }
    /// The joint edges that are welds (no degree of freedom), ascending.
    pub fn welds(&self) -> &[usize] {
        &self.welds
    }
    /// Joint edge of each actuator.
    pub fn actuator_edges(&self) -> &[usize] {
        &self.actuator_edges
    }
    /// Root node.
    pub fn root(&self) -> usize {
        self.root
    }
    /// Body type of each node.
    pub fn node_type(&self) -> &[usize] {
        &self.node_type
    }
    /// Number of body types T.
    pub fn num_types(&self) -> usize {
        self.num_types
    }
}

/// Many graphs packed by concatenating nodes, joint edges and actuator edges.
///
/// Graph g owns nodes `node_offsets[g]..node_offsets[g + 1]` (likewise edges and
/// actuators); every node, edge and actuator knows its graph; edge endpoints and actuator
/// edges are global indices into the packed arrays.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GraphBatch {
    node_offsets: Vec<usize>,
    edge_offsets: Vec<usize>,
    actuator_offsets: Vec<usize>,
    node_graph: Vec<usize>,
    edge_graph: Vec<usize>,
    actuator_graph: Vec<usize>,
    edge_parent: Vec<usize>,
    edge_child: Vec<usize>,
    actuator_edge: Vec<usize>,
    root: Vec<usize>,
    node_type: Vec<usize>,
    num_types: usize,
}

impl GraphBatch {
    /// Packs the given topologies in order. All must share the number of body types.
    pub fn pack<'a>(graphs: impl IntoIterator<Item = &'a Topology>) -> Result<Self, MorphError> {
        let mut b = Self {
            node_offsets: vec![0],
            edge_offsets: vec![0],
            actuator_offsets: vec![0],
            node_graph: Vec::new(),
            edge_graph: Vec::new(),
            actuator_graph: Vec::new(),
            edge_parent: Vec::new(),
            edge_child: Vec::new(),
            actuator_edge: Vec::new(),
            root: Vec::new(),
            node_type: Vec::new(),
            num_types: 0,
        };
        for (g, t) in graphs.into_iter().enumerate() {
            if g == 0 {
                b.num_types = t.num_types;
            } else if t.num_types != b.num_types {
                return Err(MorphError::Mismatch(format!(
                    "graph {g} has {} body types, graph 0 has {}",
                    t.num_types, b.num_types
                )));
            }
            let n0 = b.node_graph.len();
            let e0 = b.edge_graph.len();
            b.node_graph.extend(std::iter::repeat_n(g, t.num_nodes));
            b.node_type.extend_from_slice(&t.node_type);
            for &(p, c) in &t.edges {
                b.edge_graph.push(g);
                b.edge_parent.push(n0 + p);
                b.edge_child.push(n0 + c);
            }
            for &e in &t.actuator_edges {
                b.actuator_graph.push(g);
                b.actuator_edge.push(e0 + e);
            }
            b.root.push(n0 + t.root);
            b.node_offsets.push(b.node_graph.len());
            b.edge_offsets.push(b.edge_graph.len());
            b.actuator_offsets.push(b.actuator_graph.len());
        }
        Ok(b)
    }

    /// Number of graphs.
    pub fn num_graphs(&self) -> usize {
        self.root.len()
    }
    /// Total nodes.
    pub fn num_nodes(&self) -> usize {
        self.node_graph.len()
    }
    /// Total joint edges.
    pub fn num_edges(&self) -> usize {
        self.edge_graph.len()
    }
    /// Total actuator edges.
    pub fn num_actuators(&self) -> usize {
        self.actuator_graph.len()
    }
    /// Node offsets per graph (length graphs + 1).
    pub fn node_offsets(&self) -> &[usize] {
        &self.node_offsets
    }
    /// Joint-edge offsets per graph (length graphs + 1).
    pub fn edge_offsets(&self) -> &[usize] {
        &self.edge_offsets
    }
    /// Actuator offsets per graph (length graphs + 1).
    pub fn actuator_offsets(&self) -> &[usize] {
        &self.actuator_offsets
    }
    /// Graph of each node.
    pub fn node_graph(&self) -> &[usize] {
        &self.node_graph
    }
    /// Graph of each joint edge.
    pub fn edge_graph(&self) -> &[usize] {
        &self.edge_graph
    }
    /// Graph of each actuator.
    pub fn actuator_graph(&self) -> &[usize] {
        &self.actuator_graph
    }
    /// Global parent node of each joint edge.
    pub fn edge_parent(&self) -> &[usize] {
        &self.edge_parent
    }
    /// Global child node of each joint edge.
    pub fn edge_child(&self) -> &[usize] {
        &self.edge_child
    }
    /// Global joint edge of each actuator.
    pub fn actuator_edge(&self) -> &[usize] {
        &self.actuator_edge
    }
    /// Global root node of each graph.
    pub fn root(&self) -> &[usize] {
        &self.root
    }
    /// Body type of each node.
    pub fn node_type(&self) -> &[usize] {
        &self.node_type
    }
    /// Number of body types T.
    pub fn num_types(&self) -> usize {
        self.num_types
    }

    /// Body types as one-hot rows (nodes × T, row-major).
    pub fn node_type_one_hot(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.node_type.len() * self.num_types];
        for (i, &t) in self.node_type.iter().enumerate() {
            out[i * self.num_types + t] = 1.0;
        }
        out
    }
}

/// Static attributes and topology of one morphology: the only input of the morphology
/// encoder (Section 4.4).
#[derive(Debug, Clone, PartialEq)]
pub struct StaticGraph {
    topology: Topology,
    node_attrs: Vec<f32>,
    edge_attrs: Vec<f32>,
}

impl StaticGraph {
    /// A static graph; `node_attrs` is N × [`NODE_STATIC_DIM`], `edge_attrs` is
    /// |E_joint| × [`EDGE_STATIC_DIM`], row-major.
    pub fn new(
        topology: Topology,
        node_attrs: Vec<f32>,
        edge_attrs: Vec<f32>,
    ) -> Result<Self, MorphError> {
        check_len(
            "static node attributes",
            node_attrs.len(),
            topology.num_nodes * NODE_STATIC_DIM,
        )?;
        check_len(
            "static edge attributes",
            edge_attrs.len(),
            topology.edges.len() * EDGE_STATIC_DIM,
        )?;
        Ok(Self {
            topology,
            node_attrs,
            edge_attrs,
        })
    }

    /// The static graph of a morphology graph (attributes rounded to `f32`); refused as
    /// [`Topology::of`] refuses.
    pub fn of(graph: &MorphologyGraph) -> Result<Self, MorphError> {
        // Rounding to f32 is intended: the model computes in single precision.
        #[allow(clippy::cast_possible_truncation)]
        let to_f32 = |rows: &[f64]| rows.iter().map(|&v| v as f32).collect::<Vec<f32>>();
        let nodes: Vec<f64> = graph.node_static().concat();
        let edges: Vec<f64> = graph.edge_static().concat();
        Ok(Self {
            topology: Topology::of(graph)?,
            node_attrs: to_f32(&nodes),
            edge_attrs: to_f32(&edges),
        })
    }

    /// The same graph with its body types capped ([`Topology::with_types_capped`]).
    pub fn with_types_capped(mut self, num_types: usize) -> Result<Self, MorphError> {
        self.topology = self.topology.with_types_capped(num_types)?;
        Ok(self)
    }

    /// Topology.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }
    /// Static node attributes (N × NODE_STATIC_DIM).
    pub fn node_attrs(&self) -> &[f32] {
        &self.node_attrs
    }
    /// Static joint-edge attributes (|E_joint| × EDGE_STATIC_DIM).
    pub fn edge_attrs(&self) -> &[f32] {
        &self.edge_attrs
    }
}

/// Many static graphs packed for one pass of the morphology encoder.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticBatch {
    batch: GraphBatch,
    node_attrs: Vec<f32>,
    edge_attrs: Vec<f32>,
}

impl StaticBatch {
    /// Packs static graphs in order.
    pub fn pack<'a>(
        graphs: impl IntoIterator<Item = &'a StaticGraph> + Clone,
    ) -> Result<Self, MorphError> {
        let batch = GraphBatch::pack(graphs.clone().into_iter().map(|g| &g.topology))?;
        let mut node_attrs = Vec::with_capacity(batch.num_nodes() * NODE_STATIC_DIM);
        let mut edge_attrs = Vec::with_capacity(batch.num_edges() * EDGE_STATIC_DIM);
        for g in graphs {
            node_attrs.extend_from_slice(&g.node_attrs);
            edge_attrs.extend_from_slice(&g.edge_attrs);
        }
        Ok(Self {
            batch,
            node_attrs,
            edge_attrs,
        })
    }

    /// The packed topology.
    pub fn batch(&self) -> &GraphBatch {
        &self.batch
    }
    /// Static node attributes (total nodes × NODE_STATIC_DIM).
    pub fn node_attrs(&self) -> &[f32] {
        &self.node_attrs
    }
    /// Static joint-edge attributes (total edges × EDGE_STATIC_DIM).
    pub fn edge_attrs(&self) -> &[f32] {
        &self.edge_attrs
    }
}

/// Dynamic features of many graphs at one time step: the input of the body encoder and the
/// local basis. It has no field for static attributes — the information separation of
/// Section 4.5 is a property of this type.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicBatch {
    batch: GraphBatch,
    node_features: Vec<f32>,
    edge_features: Vec<f32>,
}

impl DynamicBatch {
    /// A dynamic batch; `node_features` is nodes × [`NODE_DYNAMIC_DIM`], `edge_features`
    /// is joint edges × [`EDGE_DYNAMIC_DIM`] (q, q̇, action), row-major.
    pub fn new(
        batch: GraphBatch,
        node_features: Vec<f32>,
        edge_features: Vec<f32>,
    ) -> Result<Self, MorphError> {
        check_len(
            "dynamic node features",
            node_features.len(),
            batch.num_nodes() * NODE_DYNAMIC_DIM,
        )?;
        check_len(
            "dynamic edge features",
            edge_features.len(),
            batch.num_edges() * EDGE_DYNAMIC_DIM,
        )?;
        Ok(Self {
            batch,
            node_features,
            edge_features,
        })
    }

    /// The packed topology.
    pub fn batch(&self) -> &GraphBatch {
        &self.batch
    }
    /// Dynamic node features (nodes × NODE_DYNAMIC_DIM).
    pub fn node_features(&self) -> &[f32] {
        &self.node_features
    }
    /// Dynamic joint-edge features (edges × EDGE_DYNAMIC_DIM).
    pub fn edge_features(&self) -> &[f32] {
        &self.edge_features
    }
}

/// One training segment of H + 1 consecutive observations on one morphology.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Index of the segment's morphology in the batch's static graphs.
    pub graph: usize,
    /// (H + 1) × N × NODE_DYNAMIC_DIM.
    pub node_features: Vec<f32>,
    /// (H + 1) × |E_joint| × 2: joint position and velocity.
    pub edge_state: Vec<f32>,
    /// H × |E_act|: the action taken after each of the first H observations.
    pub actions: Vec<f32>,
    /// H rewards, reward t for the transition from observation t to t + 1.
    pub rewards: Vec<f32>,
    /// H flags: whether the episode terminated at observation t + 1.
    pub terminated: Vec<bool>,
    /// H + 1 flags: whether observation t is healthy (gymnasium's `is_healthy`).
    pub healthy: Vec<bool>,
    /// (H + 1) × obs_dim: the gymnasium observation vectors.
    pub observations: Vec<f32>,
}

/// B segments of H + 1 steps, packed: the unit of training data (Section 4.7).
///
/// Packed arrays are time-major: step t of every segment, then step t + 1. Within a step,
/// segment b occupies nodes `topology().node_offsets()[b]..[b + 1]` (likewise edges and
/// actuators).
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentBatch {
    statics: Vec<StaticGraph>,
    segment_graph: Vec<usize>,
    topology: GraphBatch,
    horizon: usize,
    obs_dim: usize,
    node_features: Vec<f32>,
    edge_state: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    healthy: Vec<bool>,
    observations: Vec<f32>,
}

impl SegmentBatch {
    /// Packs segments that all have horizon `horizon` and observation width `obs_dim`.
    pub fn from_segments(
        statics: Vec<StaticGraph>,
        segments: &[Segment],
        horizon: usize,
        obs_dim: usize,
    ) -> Result<Self, MorphError> {
        for (b, s) in segments.iter().enumerate() {
            check_index(&format!("segment {b} graph"), s.graph, statics.len())?;
        }
        let topology = GraphBatch::pack(segments.iter().map(|s| &statics[s.graph].topology))?;
        let steps = horizon + 1;
        let b_count = segments.len();
        let (nn, ne, na) = (
            topology.num_nodes(),
            topology.num_edges(),
            topology.num_actuators(),
        );
        let mut node_features = vec![0.0; steps * nn * NODE_DYNAMIC_DIM];
        let mut edge_state = vec![0.0; steps * ne * 2];
        let mut actions = vec![0.0; horizon * na];
        let mut rewards = vec![0.0; horizon * b_count];
        let mut terminated = vec![false; horizon * b_count];
        let mut healthy = vec![false; steps * b_count];
        let mut observations = vec![0.0; steps * b_count * obs_dim];
        for (b, s) in segments.iter().enumerate() {
            let t = &statics[s.graph].topology;
            let (n, e, a) = (t.num_nodes, t.edges.len(), t.actuator_edges.len());
            let what = |field: &str| format!("segment {b} {field}");
            check_len(
                &what("node_features"),
                s.node_features.len(),
                steps * n * NODE_DYNAMIC_DIM,
            )?;
            check_len(&what("edge_state"), s.edge_state.len(), steps * e * 2)?;
            check_len(&what("actions"), s.actions.len(), horizon * a)?;
            check_len(&what("rewards"), s.rewards.len(), horizon)?;
            check_len(&what("terminated"), s.terminated.len(), horizon)?;
            check_len(&what("healthy"), s.healthy.len(), steps)?;
            check_len(&what("observations"), s.observations.len(), steps * obs_dim)?;
            let (n0, e0, a0) = (
                topology.node_offsets[b],
                topology.edge_offsets[b],
                topology.actuator_offsets[b],
            );
            for step in 0..steps {
                let dst = (step * nn + n0) * NODE_DYNAMIC_DIM;
                let src = step * n * NODE_DYNAMIC_DIM;
                node_features[dst..dst + n * NODE_DYNAMIC_DIM]
                    .copy_from_slice(&s.node_features[src..src + n * NODE_DYNAMIC_DIM]);
                let dst = (step * ne + e0) * 2;
                edge_state[dst..dst + e * 2]
                    .copy_from_slice(&s.edge_state[step * e * 2..(step + 1) * e * 2]);
                healthy[step * b_count + b] = s.healthy[step];
                let dst = (step * b_count + b) * obs_dim;
                observations[dst..dst + obs_dim]
                    .copy_from_slice(&s.observations[step * obs_dim..(step + 1) * obs_dim]);
            }
            for step in 0..horizon {
                let dst = step * na + a0;
                actions[dst..dst + a].copy_from_slice(&s.actions[step * a..(step + 1) * a]);
                rewards[step * b_count + b] = s.rewards[step];
                terminated[step * b_count + b] = s.terminated[step];
            }
        }
        Ok(Self {
            statics,
            segment_graph: segments.iter().map(|s| s.graph).collect(),
            topology,
            horizon,
            obs_dim,
            node_features,
            edge_state,
            actions,
            rewards,
            terminated,
            healthy,
            observations,
        })
    }

    /// Number of segments B.
    pub fn batch_size(&self) -> usize {
        self.segment_graph.len()
    }
    /// Horizon H (each segment has H + 1 observations and H actions).
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// Width of the gymnasium observation vector.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// The distinct morphologies of the batch.
    pub fn statics(&self) -> &[StaticGraph] {
        &self.statics
    }
    /// Morphology (index into [`Self::statics`]) of each segment.
    pub fn segment_graph(&self) -> &[usize] {
        &self.segment_graph
    }
    /// The B segment graphs packed (segment b is graph b).
    pub fn topology(&self) -> &GraphBatch {
        &self.topology
    }
    /// Dynamic node features, (H + 1) × nodes × NODE_DYNAMIC_DIM.
    pub fn node_features(&self) -> &[f32] {
        &self.node_features
    }
    /// Joint position and velocity, (H + 1) × edges × 2.
    pub fn edge_state(&self) -> &[f32] {
        &self.edge_state
    }
    /// Actions, H × actuators.
    pub fn actions(&self) -> &[f32] {
        &self.actions
    }
    /// Rewards, H × B.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
    /// Termination flags, H × B.
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }
    /// Health flags, (H + 1) × B.
    pub fn healthy(&self) -> &[bool] {
        &self.healthy
    }
    /// Gymnasium observations, (H + 1) × B × obs_dim.
    pub fn observations(&self) -> &[f32] {
        &self.observations
    }

    /// The dynamic batch of observation `step` (0..=H) with `actions` placed on the joint
    /// edges (length = actuators; unactuated edges get 0). `None` for actions uses the
    /// segment's own action at `step` (zeros at step H, which has no action).
    pub fn dynamic_step(
        &self,
        step: usize,
        actions: Option<&[f32]>,
    ) -> Result<DynamicBatch, MorphError> {
        check_index("step", step, self.horizon + 1)?;
        let (nn, ne, na) = (
            self.topology.num_nodes(),
            self.topology.num_edges(),
            self.topology.num_actuators(),
        );
        let own;
        let actions = match actions {
            Some(a) => {
                check_len("actions", a.len(), na)?;
                a
            }
            None if step < self.horizon => &self.actions[step * na..(step + 1) * na],
            None => {
                own = vec![0.0; na];
                &own
            }
        };
        let nodes = self.node_features
            [step * nn * NODE_DYNAMIC_DIM..(step + 1) * nn * NODE_DYNAMIC_DIM]
            .to_vec();
        let mut edges = vec![0.0; ne * EDGE_DYNAMIC_DIM];
        for e in 0..ne {
            let src = (step * ne + e) * 2;
            edges[e * EDGE_DYNAMIC_DIM] = self.edge_state[src];
            edges[e * EDGE_DYNAMIC_DIM + 1] = self.edge_state[src + 1];
        }
        for (a, &e) in self.topology.actuator_edge().iter().enumerate() {
            edges[e * EDGE_DYNAMIC_DIM + crate::schema::EDGE_ACTION_COLUMN] = actions[a];
        }
        DynamicBatch::new(self.topology.clone(), nodes, edges)
    }
}

/// Two segment batches of equal shape whose segment b share start pose and actions but run
/// on two morphologies (the paired-morphology loss).
#[derive(Debug, Clone, PartialEq)]
pub struct PairedSegmentBatch {
    /// Segments on the first morphology of each pair.
    pub first: SegmentBatch,
    /// The same starts and actions on the second morphology.
    pub second: SegmentBatch,
}

/// Where training data comes from: graphop-splits implements it over its datasets, the
/// world-model trainer consumes it.
///
/// Determinism contract: the same source state and the same `seed` give the same batch.
pub trait SegmentSource {
    /// The source's error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// `batch_size` segments of `horizon + 1` observations, drawn with `seed`.
    fn next_batch(
        &mut self,
        seed: u64,
        batch_size: usize,
        horizon: usize,
    ) -> Result<SegmentBatch, Self::Error>;

    /// `batch_size` paired segments, drawn with `seed`, each whole from its aligned start
    /// (both sides start at one state at the aligned pose and share their actions); `None`
    /// if the source has no pairs.
    fn next_paired_batch(
        &mut self,
        seed: u64,
        batch_size: usize,
    ) -> Result<Option<PairedSegmentBatch>, Self::Error> {
        let _ = (seed, batch_size);
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::tests::{MODELS, canonical};

    fn graph(name: &str) -> MorphologyGraph {
        MorphologyGraph::from_mjcf(&canonical(name)).unwrap()
    }

    #[test]
    fn capped_types_keep_the_width_and_type_deeper_bodies_as_the_last() {
        let hopper = Topology::of(&graph("hopper")).unwrap();
        assert_eq!(hopper.node_type(), &[0, 1, 2, 3]);
        let capped = hopper.clone().with_types_capped(3).unwrap();
        assert_eq!(capped.node_type(), &[0, 1, 2, 2]);
        assert_eq!(capped.num_types(), 3);
        assert_eq!(hopper.clone().with_types_capped(4).unwrap(), hopper);
        assert!(hopper.with_types_capped(0).is_err());
    }

    #[test]
    fn packing_offsets_membership_and_global_endpoints() {
        let hopper = Topology::of(&graph("hopper")).unwrap();
        let walker = Topology::of(&graph("walker2d")).unwrap();
        let b = GraphBatch::pack([&hopper, &walker, &hopper]).unwrap();
        assert_eq!(b.num_graphs(), 3);
        assert_eq!(b.node_offsets(), &[0, 4, 11, 15]);
        assert_eq!(b.edge_offsets(), &[0, 3, 9, 12]);
        assert_eq!(b.actuator_offsets(), &[0, 3, 9, 12]);
        assert_eq!(b.root(), &[0, 4, 11]);
        for e in 0..b.num_edges() {
            let g = b.edge_graph()[e];
            assert_eq!(b.node_graph()[b.edge_parent()[e]], g);
            assert_eq!(b.node_graph()[b.edge_child()[e]], g);
        }
        for a in 0..b.num_actuators() {
            assert_eq!(b.edge_graph()[b.actuator_edge()[a]], b.actuator_graph()[a]);
        }
        assert_eq!((b.edge_parent()[3], b.edge_child()[3]), (4, 5));
        let one_hot = b.node_type_one_hot();
        assert_eq!(one_hot.len(), 15 * 4);
        assert_eq!(one_hot.iter().sum::<f32>(), 15.0);
    }

    #[test]
    fn constructors_check_shapes_and_indices() {
        let t = Topology::of(&graph("hopper")).unwrap();
        assert!(
            StaticGraph::new(
                t.clone(),
                vec![0.0; 4 * NODE_STATIC_DIM],
                vec![0.0; 3 * EDGE_STATIC_DIM]
            )
            .is_ok()
        );
        assert!(matches!(
            StaticGraph::new(t.clone(), vec![0.0; 5], vec![]),
            Err(MorphError::Shape { .. })
        ));
        assert!(matches!(
            Topology::new(2, vec![(0, 2)], vec![], 0, vec![0, 1], 2),
            Err(MorphError::Index { .. })
        ));
        assert!(matches!(
            Topology::new(2, vec![(0, 1)], vec![1], 0, vec![0, 1], 2),
            Err(MorphError::Index { .. })
        ));
        // Welds: existing, ascending, unactuated edges.
        let chain = Topology::new(3, vec![(0, 1), (1, 2)], vec![1], 0, vec![0, 1, 2], 3).unwrap();
        assert_eq!(chain.clone().with_welds(vec![0]).unwrap().welds(), [0]);
        assert!(matches!(
            chain.clone().with_welds(vec![2]),
            Err(MorphError::Index { .. })
        ));
        assert!(matches!(
            chain.clone().with_welds(vec![1]),
            Err(MorphError::Mismatch(_))
        ));
        assert!(matches!(
            chain.with_welds(vec![0, 0]),
            Err(MorphError::Mismatch(_))
        ));
        let b = GraphBatch::pack([&t]).unwrap();
        assert!(
            DynamicBatch::new(
                b.clone(),
                vec![0.0; 4 * NODE_DYNAMIC_DIM],
                vec![0.0; 3 * EDGE_DYNAMIC_DIM]
            )
            .is_ok()
        );
        assert!(matches!(
            DynamicBatch::new(b, vec![0.0; 4], vec![]),
            Err(MorphError::Shape { .. })
        ));
    }

    fn segment(g: usize, n: usize, e: usize, a: usize, h: usize, obs: usize, base: f32) -> Segment {
        let ramp = |len: usize| (0..len).map(|i| base + i as f32).collect::<Vec<f32>>();
        Segment {
            graph: g,
            node_features: ramp((h + 1) * n * NODE_DYNAMIC_DIM),
            edge_state: ramp((h + 1) * e * 2),
            actions: ramp(h * a),
            rewards: ramp(h),
            terminated: (0..h).map(|t| t + 1 == h).collect(),
            healthy: vec![true; h + 1],
            observations: ramp((h + 1) * obs),
        }
    }

    #[test]
    fn segments_pack_time_major_and_give_dynamic_steps() {
        let statics: Vec<StaticGraph> = MODELS[..2]
            .iter()
            .map(|m| StaticGraph::of(&graph(m)).unwrap())
            .collect();
        let h = 3;
        let segs = [
            segment(0, 4, 3, 3, h, 11, 0.0),
            segment(1, 7, 6, 6, h, 11, 1000.0),
        ];
        let batch = SegmentBatch::from_segments(statics.clone(), &segs, h, 11).unwrap();
        assert_eq!((batch.batch_size(), batch.horizon()), (2, 3));
        assert_eq!(batch.node_features().len(), 4 * 11 * NODE_DYNAMIC_DIM);
        // Step 1 of segment 1 starts after step 1 of segment 0.
        let at = (11 + 4) * NODE_DYNAMIC_DIM;
        assert_eq!(
            batch.node_features()[at],
            1000.0 + (7 * NODE_DYNAMIC_DIM) as f32
        );
        assert_eq!(batch.rewards()[2 * 2 + 1], 1002.0);
        let step = batch.dynamic_step(1, None).unwrap();
        let ef = step.edge_features();
        // Edge 0 of segment 0 at step 1: q, qdot from edge_state, action from actions[1].
        assert_eq!(&ef[..3], &[6.0, 7.0, 3.0]);
        let last = batch.dynamic_step(h, None).unwrap();
        assert!(
            last.edge_features()
                .iter()
                .skip(2)
                .step_by(3)
                .all(|&a| a == 0.0)
        );
        assert!(batch.dynamic_step(h + 1, None).is_err());
        assert!(batch.dynamic_step(0, Some(&[0.0; 2])).is_err());
        let mut bad = segs.clone();
        bad[1].rewards.pop();
        assert!(matches!(
            SegmentBatch::from_segments(statics.clone(), &bad, h, 11),
            Err(MorphError::Shape { .. })
        ));
        let mut bad = segs;
        bad[0].graph = 5;
        assert!(matches!(
            SegmentBatch::from_segments(statics, &bad, h, 11),
            Err(MorphError::Index { .. })
        ));
    }

    #[test]
    fn static_batches_concatenate_attributes() {
        let statics: Vec<StaticGraph> = MODELS
            .iter()
            .map(|m| StaticGraph::of(&graph(m)).unwrap())
            .collect();
        let sb = StaticBatch::pack(statics.iter()).unwrap();
        assert_eq!(sb.batch().num_nodes(), 18);
        assert_eq!(sb.node_attrs().len(), 18 * NODE_STATIC_DIM);
        assert_eq!(sb.edge_attrs().len(), 15 * EDGE_STATIC_DIM);
        assert_eq!(
            &sb.node_attrs()[4 * NODE_STATIC_DIM..5 * NODE_STATIC_DIM],
            &statics[1].node_attrs()[..NODE_STATIC_DIM]
        );
    }
}
