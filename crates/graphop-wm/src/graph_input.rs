//! Packed graph inputs of the model, split by information content (Sec. 4.1, 4.5).
//!
//! Within a robot family the topology is fixed, so a batch is `G` copies of one
//! [`FamilyTopology`]: graph `g` owns node rows `g·N .. (g+1)·N`, edge rows `g·E ..` and
//! actuator rows `g·A ..`. On a tape the copies become a [`PackedTopology`] of membership
//! indices. The inputs are then split by type:
//! - [`DynamicInput`]: dynamic node and joint-edge features — the only input of the encoder
//!   and of the local basis. It has no field for static attributes.
//! - [`StaticInput`]: static node and joint-edge attributes — the input of the morphology
//!   encoder G_ψ (and of the heads that use p_e).

use crate::error::{Result, input_err};
use graphop_tensor::{Idx, Tape, Tensor, Var};

/// The fixed topology of a family: body nodes, joint edges (parent → child; some of them
/// welds, without a degree of freedom) and actuator edges mapped onto joint edges.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FamilyTopology {
    n_nodes: usize,
    root: usize,
    node_type: Vec<usize>,
    joint_edges: Vec<(usize, usize)>,
    welds: Vec<usize>,
    actuator_edges: Vec<usize>,
}

impl FamilyTopology {
    /// Checks that the joint edges form a tree rooted at `root` (every other node is the
    /// child of exactly one edge) and that actuators name existing joint edges.
    pub fn new(
        n_nodes: usize,
        root: usize,
        node_type: Vec<usize>,
        joint_edges: Vec<(usize, usize)>,
        actuator_edges: Vec<usize>,
    ) -> Result<Self> {
        if n_nodes == 0 {
            return Err(input_err(
                "topology.n_nodes",
                "a graph needs at least one body node",
            ));
        }
        if root >= n_nodes {
            return Err(input_err(
                "topology.root",
                format!("root {root} outside {n_nodes} nodes"),
            ));
        }
        if node_type.len() != n_nodes {
            return Err(input_err(
                "topology.node_type",
                format!("{} types for {n_nodes} nodes", node_type.len()),
            ));
        }
        if joint_edges.len() + 1 != n_nodes {
            return Err(input_err(
                "topology.joint_edges",
                format!(
                    "a kinematic tree of {n_nodes} nodes has {} edges, got {}",
                    n_nodes - 1,
                    joint_edges.len()
                ),
            ));
        }
        let mut has_parent = vec![false; n_nodes];
        for (k, &(p, c)) in joint_edges.iter().enumerate() {
            if p >= n_nodes || c >= n_nodes || p == c {
                return Err(input_err(
                    format!("topology.joint_edges[{k}]"),
                    format!("({p}, {c}) is not an edge between two of {n_nodes} nodes"),
                ));
            }
            if c == root || has_parent[c] {
                return Err(input_err(
                    format!("topology.joint_edges[{k}]"),
                    format!("node {c} is the root or already has a parent"),
                ));
            }
            has_parent[c] = true;
        }
        for (k, &e) in actuator_edges.iter().enumerate() {
            if e >= joint_edges.len() {
                return Err(input_err(
                    format!("topology.actuator_edges[{k}]"),
                    format!("joint edge {e} outside {} edges", joint_edges.len()),
                ));
            }
        }
        Ok(Self {
            n_nodes,
            root,
            node_type,
            joint_edges,
            welds: Vec::new(),
            actuator_edges,
        })
    }

    /// The same topology with the joint edges `welds` (ascending, unactuated) marked as
    /// welds: edges without a degree of freedom, which have no `(q, q̇)` columns in the
    /// observation (Ant's hip links).
    pub fn with_welds(mut self, welds: Vec<usize>) -> Result<Self> {
        for (k, &e) in welds.iter().enumerate() {
            if e >= self.joint_edges.len() || (k > 0 && welds[k - 1] >= e) {
                return Err(input_err(
                    format!("topology.welds[{k}]"),
                    format!(
                        "weld edges must ascend within {} edges",
                        self.joint_edges.len()
                    ),
                ));
            }
            if self.actuator_edges.contains(&e) {
                return Err(input_err(
                    format!("topology.welds[{k}]"),
                    format!("edge {e} is driven by an actuator"),
                ));
            }
        }
        self.welds = welds;
        Ok(self)
    }

    /// Hopper's topology (torso → thigh → leg → foot, every hinge actuated, 4 body types).
    pub fn hopper() -> Self {
        Self::new(
            4,
            0,
            vec![0, 1, 2, 3],
            vec![(0, 1), (1, 2), (2, 3)],
            vec![0, 1, 2],
        )
        .expect("hopper is a tree")
    }

    /// HalfCheetah's topology (torso → back thigh → shin → foot and torso → front thigh →
    /// shin → foot; every hinge actuated; body type = depth in the tree).
    pub fn half_cheetah() -> Self {
        Self::new(
            7,
            0,
            vec![0, 1, 2, 3, 1, 2, 3],
            vec![(0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6)],
            (0..6).collect(),
        )
        .expect("half_cheetah is a tree")
    }

    /// Number of body nodes N.
    pub fn n_nodes(&self) -> usize {
        self.n_nodes
    }

    /// Number of joint edges |E_joint| (welds included).
    pub fn n_joints(&self) -> usize {
        self.joint_edges.len()
    }

    /// The joint edges that are welds, ascending.
    pub fn welds(&self) -> &[usize] {
        &self.welds
    }

    /// The joint edges with a degree of freedom (not welds), in edge order: the edges with
    /// `(q, q̇)` columns in the observation.
    pub fn dof_edges(&self) -> Vec<usize> {
        (0..self.joint_edges.len())
            .filter(|e| self.welds.binary_search(e).is_err())
            .collect()
    }

    /// Number of actuator edges |E_act|.
    pub fn n_actuators(&self) -> usize {
        self.actuator_edges.len()
    }

    /// The root body.
    pub fn root(&self) -> usize {
        self.root
    }

    /// Body type of each node.
    pub fn node_types(&self) -> &[usize] {
        &self.node_type
    }

    /// Joint edges as (parent, child).
    pub fn joint_edges(&self) -> &[(usize, usize)] {
        &self.joint_edges
    }

    /// Joint edge of each actuator.
    pub fn actuator_edges(&self) -> &[usize] {
        &self.actuator_edges
    }

    /// Every number of the topology and the batch size `graphs`, then a 0 (the array
    /// counter of [`PackedTopology::register`]): the key of its registered index arrays.
    fn key(&self, graphs: usize) -> Vec<usize> {
        let mut k = vec![graphs, self.n_nodes, self.root, self.node_type.len()];
        k.extend(&self.node_type);
        k.push(self.joint_edges.len());
        k.extend(self.joint_edges.iter().flat_map(|&(p, c)| [p, c]));
        k.push(self.actuator_edges.len());
        k.extend(&self.actuator_edges);
        k.push(self.welds.len());
        k.extend(&self.welds);
        k.push(0);
        k
    }

    /// The oriented incidence matrix E (N × |E_joint|): −1 at the parent, +1 at the child.
    pub fn incidence(&self) -> Tensor {
        let e = self.n_joints();
        let mut t = Tensor::zeros(self.n_nodes, e);
        for (k, &(p, c)) in self.joint_edges.iter().enumerate() {
            t.data_mut()[p * e + k] = -1.0;
            t.data_mut()[c * e + k] = 1.0;
        }
        t
    }
}

/// `G` copies of a [`FamilyTopology`] registered on one tape as membership indices.
#[derive(Clone, Copy, Debug)]
pub struct PackedTopology {
    /// Number of graphs G.
    pub graphs: usize,
    /// Nodes per graph N.
    pub nodes: usize,
    /// Joint edges per graph (welds included).
    pub joints: usize,
    /// Joint edges with a degree of freedom per graph (the observation's joint columns).
    pub dof_joints: usize,
    /// With welds: the rows of the degree-of-freedom edges among the G·E edge rows (len
    /// G·`dof_joints`, bound G·E), and the G·E × 1 constant that is 1 on them and 0 on the
    /// welds. `None` without welds (every edge has a degree of freedom).
    pub dof: Option<(Idx, Var)>,
    /// Actuators per graph.
    pub actuators: usize,
    /// Graph of each node (len G·N, bound G): segment index and per-graph → per-node gather.
    pub node_graph: Idx,
    /// Graph of each joint edge (len G·E, bound G).
    pub edge_graph: Idx,
    /// Graph of each actuator (len G·A, bound G).
    pub actuator_graph: Idx,
    /// Parent node of each joint edge (len G·E, bound G·N).
    pub edge_parent: Idx,
    /// Child node of each joint edge (len G·E, bound G·N).
    pub edge_child: Idx,
    /// Node of each row of `[edges; edges]` (len 2·G·E, bound G·N): parents, then children;
    /// aggregates incident edge features onto nodes.
    pub incident: Idx,
    /// Root node of each graph (len G, bound G·N).
    pub root: Idx,
    /// Joint edge of each actuator (len G·A, bound G·E): gathers edge rows of actuators and
    /// scatters actuator commands onto their edges.
    pub actuator_edge: Idx,
    /// Parent node of each actuated edge (len G·A, bound G·N).
    pub actuator_parent: Idx,
    /// Child node of each actuated edge (len G·A, bound G·N).
    pub actuator_child: Idx,
    /// One-hot body type of each node (G·N × T), a constant.
    pub node_type: Var,
    /// Flat positions in the packed `G·N × N` operator of the entries of `E Diag(w) Eᵀ`
    /// (len 4·G·E, bound G·N·N): `(child, child)` of every edge, then `(parent, parent)`,
    /// `(child, parent)`, `(parent, child)`; the first two receive `+w_e`, the others `−w_e`.
    pub operator_slots: Idx,
}

impl PackedTopology {
    /// Registers `graphs` copies of `topo` on `tape`; `body_types` is the one-hot width.
    pub fn register(
        tape: &mut Tape<'_>,
        topo: &FamilyTopology,
        graphs: usize,
        body_types: usize,
    ) -> Result<Self> {
        if graphs == 0 {
            return Err(input_err("batch", "a batch needs at least one graph"));
        }
        check_body_types(topo, body_types)?;
        let (n, e, a) = (topo.n_nodes, topo.n_joints(), topo.n_actuators());
        let g = graphs;
        let rep = |per: usize| (0..g).flat_map(move |k| std::iter::repeat_n(k, per));
        // Every array straight from the topology: no intermediate vectors per pass.
        let edges = &topo.joint_edges;
        let acts = &topo.actuator_edges;
        // Node row of an edge end in graph k.
        let ends = move |end: EdgeEnd| {
            (0..g).flat_map(move |k| edges.iter().map(move |&pc| k * n + end(pc)))
        };
        let per_act = move |end: EdgeEnd| {
            (0..g).flat_map(move |k| acts.iter().map(move |&j| k * n + end(edges[j])))
        };
        // Keyed by the topology and batch size: a workspace that registered the same
        // copies on its previous tape reuses the arrays instead of rebuilding them.
        let mut key = topo.key(g);
        let mut index = |tape: &mut Tape<'_>, entries: &mut dyn Iterator<Item = usize>, bound| {
            *key.last_mut().expect("key ends in the array number") += 1;
            tape.index_keyed(&key, bound, |buf| buf.extend(entries.map(|e| e as u32)))
        };
        let node_graph = index(tape, &mut rep(n), g)?;
        let edge_graph = index(tape, &mut rep(e), g)?;
        let actuator_graph = index(tape, &mut rep(a), g)?;
        let dof = register_dof(tape, topo, graphs)?;
        let edge_parent = index(tape, &mut ends(parent_end), g * n)?;
        let edge_child = index(tape, &mut ends(child_end), g * n)?;
        let incident = index(tape, &mut ends(parent_end).chain(ends(child_end)), g * n)?;
        let root = index(tape, &mut (0..g).map(|k| k * n + topo.root), g * n)?;
        let mut act_edge = (0..g).flat_map(move |k| acts.iter().map(move |&j| k * e + j));
        let actuator_edge = index(tape, &mut act_edge, g * e)?;
        let actuator_parent = index(tape, &mut per_act(parent_end), g * n)?;
        let actuator_child = index(tape, &mut per_act(child_end), g * n)?;
        // Flat position of entry (row end, column end) of every edge in the G·N × N operator.
        let slot = move |row: EdgeEnd, col: EdgeEnd| {
            (0..g).flat_map(move |k| edges.iter().map(move |&pc| (k * n + row(pc)) * n + col(pc)))
        };
        let mut slots = slot(child_end, child_end)
            .chain(slot(parent_end, parent_end))
            .chain(slot(child_end, parent_end))
            .chain(slot(parent_end, child_end));
        let node_type = tape.constant_with(g * n, body_types, |buf| {
            body_type_onehot(topo, body_types, buf)
        });
        let operator_slots = index(tape, &mut slots, g * n * n)?;
        Ok(Self {
            graphs,
            nodes: n,
            joints: e,
            dof_joints: e - topo.welds.len(),
            dof,
            actuators: a,
            node_graph,
            edge_graph,
            actuator_graph,
            edge_parent,
            edge_child,
            incident,
            root,
            actuator_edge,
            actuator_parent,
            actuator_child,
            node_type,
            operator_slots,
        })
    }

    /// Total node rows G·N.
    pub fn node_rows(&self) -> usize {
        self.graphs * self.nodes
    }

    /// Total joint-edge rows G·E.
    pub fn edge_rows(&self) -> usize {
        self.graphs * self.joints
    }

    /// Total actuator rows G·A.
    pub fn actuator_rows(&self) -> usize {
        self.graphs * self.actuators
    }

    fn check(&self, what: &str, v: Var, rows: usize, cols: usize) -> Result<()> {
        if v.shape() != (rows, cols) {
            return Err(input_err(
                what,
                format!(
                    "expected [{rows} x {cols}], got [{} x {}]",
                    v.rows(),
                    v.cols()
                ),
            ));
        }
        Ok(())
    }
}

/// One end of a joint edge `(parent, child)`.
type EdgeEnd = fn((usize, usize)) -> usize;

/// The parent node of a joint edge.
fn parent_end((p, _): (usize, usize)) -> usize {
    p
}

/// The child node of a joint edge.
fn child_end((_, c): (usize, usize)) -> usize {
    c
}

/// Refuses a node type outside the one-hot width.
fn check_body_types(topo: &FamilyTopology, body_types: usize) -> Result<()> {
    match topo
        .node_type
        .iter()
        .enumerate()
        .find(|&(_, &t)| t >= body_types)
    {
        Some((i, &t)) => Err(input_err(
            format!("topology.node_type[{i}]"),
            format!("type {t} outside {body_types} body types"),
        )),
        None => Ok(()),
    }
}

/// The `G·N × body_types` one-hot of every node's body type.
fn body_type_onehot(topo: &FamilyTopology, body_types: usize, onehot: &mut [f32]) {
    onehot.fill(0.0);
    for (row, &t) in onehot
        .chunks_exact_mut(body_types)
        .zip(topo.node_type.iter().cycle())
    {
        row[t] = 1.0;
    }
}

/// For a topology with welds: the rows of the edges that move and their 0/1 mask over all
/// `G·E` edge rows (`None` without welds: every edge moves).
fn register_dof(
    tape: &mut Tape<'_>,
    topo: &FamilyTopology,
    graphs: usize,
) -> Result<Option<(Idx, Var)>> {
    if topo.welds.is_empty() {
        return Ok(None);
    }
    let e = topo.n_joints();
    let per_graph = topo.dof_edges();
    let rows: Vec<usize> = (0..graphs)
        .flat_map(|g| per_graph.iter().map(move |&k| g * e + k))
        .collect();
    let mut mask = vec![0.0f32; graphs * e];
    for &r in &rows {
        mask[r] = 1.0;
    }
    Ok(Some((
        tape.index(&rows, graphs * e)?,
        tape.constant_from(graphs * e, 1, &mask)?,
    )))
}

/// Dynamic features of a packed batch: the only input of the body encoder and of the local
/// basis. By construction it carries no static morphology attribute (Sec. 4.5).
#[derive(Clone, Copy, Debug)]
pub struct DynamicInput {
    topo: PackedTopology,
    node_features: Var,
    edge_features: Var,
}

impl DynamicInput {
    /// Wraps dynamic node features x^v (G·N × node_dynamic) and joint-edge features
    /// x^e = [q, q̇, a] (G·E × 3).
    pub fn new(
        topo: PackedTopology,
        node_features: Var,
        edge_features: Var,
        node_dim: usize,
    ) -> Result<Self> {
        topo.check(
            "dynamic.node_features",
            node_features,
            topo.node_rows(),
            node_dim,
        )?;
        topo.check("dynamic.edge_features", edge_features, topo.edge_rows(), 3)?;
        Ok(Self {
            topo,
            node_features,
            edge_features,
        })
    }

    /// The same nodes with other joint-edge features (the rollout's `[q, q̇, a_t]`).
    pub fn with_edge_features(&self, edge_features: Var) -> Result<Self> {
        self.topo.check(
            "dynamic.edge_features",
            edge_features,
            self.topo.edge_rows(),
            3,
        )?;
        Ok(Self {
            edge_features,
            ..*self
        })
    }

    /// The packed topology.
    pub fn topology(&self) -> &PackedTopology {
        &self.topo
    }

    /// The joint-edge part.
    pub fn edges(&self) -> DynamicEdges {
        DynamicEdges {
            topo: self.topo,
            edge_features: self.edge_features,
        }
    }

    /// x^v, G·N × node_dynamic.
    pub fn node_features(&self) -> Var {
        self.node_features
    }

    /// x^e = [q, q̇, a], G·E × 3.
    pub fn edge_features(&self) -> Var {
        self.edge_features
    }
}

/// Dynamic joint-edge features alone (`[q, q̇, a]`): the input of the basis and the gates
/// inside a latent rollout, where no node observation exists. No static attributes.
#[derive(Clone, Copy, Debug)]
pub struct DynamicEdges {
    topo: PackedTopology,
    edge_features: Var,
}

impl DynamicEdges {
    /// Wraps joint-edge features x^e = [q, q̇, a] (G·E × 3).
    pub fn new(topo: PackedTopology, edge_features: Var) -> Result<Self> {
        topo.check("dynamic.edge_features", edge_features, topo.edge_rows(), 3)?;
        Ok(Self {
            topo,
            edge_features,
        })
    }

    /// The packed topology.
    pub fn topology(&self) -> &PackedTopology {
        &self.topo
    }

    /// x^e = [q, q̇, a], G·E × 3.
    pub fn edge_features(&self) -> Var {
        self.edge_features
    }
}

/// Static morphology attributes of a packed batch: the input of G_ψ.
#[derive(Clone, Copy, Debug)]
pub struct StaticInput {
    topo: PackedTopology,
    node_attributes: Var,
    edge_attributes: Var,
}

impl StaticInput {
    /// Wraps static node attributes p^v (G·N × node_static) and joint-edge attributes p^e
    /// (G·E × edge_static).
    pub fn new(
        topo: PackedTopology,
        node_attributes: Var,
        edge_attributes: Var,
        node_dim: usize,
        edge_dim: usize,
    ) -> Result<Self> {
        topo.check(
            "static.node_attributes",
            node_attributes,
            topo.node_rows(),
            node_dim,
        )?;
        topo.check(
            "static.edge_attributes",
            edge_attributes,
            topo.edge_rows(),
            edge_dim,
        )?;
        Ok(Self {
            topo,
            node_attributes,
            edge_attributes,
        })
    }

    /// The packed topology.
    pub fn topology(&self) -> &PackedTopology {
        &self.topo
    }

    /// p^v, G·N × node_static.
    pub fn node_attributes(&self) -> Var {
        self.node_attributes
    }

    /// p^e, G·E × edge_static.
    pub fn edge_attributes(&self) -> Var {
        self.edge_attributes
    }
}

/// Edge features `[q, q̇, a]` from per-edge `[q, q̇]` (G·E × 2) and per-actuator commands
/// (G·A × 1); unactuated joint edges get a = 0.
pub fn edge_features_with_actions(
    tape: &mut Tape<'_>,
    topo: &PackedTopology,
    q_qd: Var,
    actions: Var,
) -> Result<Var> {
    topo.check("edge q, q̇", q_qd, topo.edge_rows(), 2)?;
    topo.check("actions", actions, topo.actuator_rows(), 1)?;
    let a_edge = tape.scatter_add_rows(actions, topo.actuator_edge)?;
    Ok(tape.concat_cols(&[q_qd, a_edge])?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topology_rejects_non_trees() {
        let err = FamilyTopology::new(3, 0, vec![0; 3], vec![(0, 1), (0, 1)], vec![]).unwrap_err();
        assert!(err.to_string().contains("topology.joint_edges[1]"), "{err}");
        let err = FamilyTopology::new(3, 0, vec![0; 3], vec![(0, 1)], vec![]).unwrap_err();
        assert!(err.to_string().contains("has 2 edges, got 1"), "{err}");
        let err = FamilyTopology::new(2, 0, vec![0; 2], vec![(0, 1)], vec![3]).unwrap_err();
        assert!(
            err.to_string().contains("topology.actuator_edges[0]"),
            "{err}"
        );
    }

    #[test]
    fn incidence_is_oriented() {
        let e = FamilyTopology::hopper().incidence();
        assert_eq!(e.row(0).unwrap(), &[-1.0, 0.0, 0.0]);
        assert_eq!(e.row(1).unwrap(), &[1.0, -1.0, 0.0]);
        assert_eq!(e.row(3).unwrap(), &[0.0, 0.0, 1.0]);
    }
}
