//! The narrow `WorldModel` interface through which the benchmark and the planner drive every
//! model alike, and its implementation by GraphOp-WM.

use crate::error::{Result, input_err};
use crate::graph_input::{
    DynamicEdges, DynamicInput, FamilyTopology, PackedTopology, StaticInput,
    edge_features_with_actions,
};
use crate::model::{GraphOpWm, OperatorFactors, Transition};
use crate::nn::ParamMode;
use graphop_morph::{GraphBatch, SegmentBatch, StaticGraph};
use graphop_tensor::{Tape, Tensor, Var};

/// Repeats each of the `graphs` row blocks of `t` `k` times in place (graph g becomes graphs
/// `g·k .. (g+1)·k`).
fn repeat_blocks(t: &Tensor, graphs: usize, k: usize) -> Tensor {
    let per = t.rows() / graphs.max(1) * t.cols();
    let mut data = Vec::with_capacity(t.len() * k);
    for block in t.data().chunks_exact(per.max(1)).take(graphs) {
        for _ in 0..k {
            data.extend_from_slice(block);
        }
    }
    Tensor::from_vec(t.rows() * k, t.cols(), data).expect("repeated blocks fill the shape")
}

/// The static side of a batch: `G` graphs of one family with their static attributes.
#[derive(Clone, Debug, PartialEq)]
pub struct MorphologyBatch {
    family: FamilyTopology,
    graphs: usize,
    node_attributes: Tensor,
    edge_attributes: Tensor,
}

impl MorphologyBatch {
    /// Static node attributes (G·N × P_v) and joint-edge attributes (G·E × P_e) of `graphs`
    /// graphs with topology `family`.
    pub fn new(
        family: FamilyTopology,
        graphs: usize,
        node_attributes: Tensor,
        edge_attributes: Tensor,
    ) -> Result<Self> {
        if graphs == 0 {
            return Err(input_err("morphology batch", "needs at least one graph"));
        }
        if node_attributes.rows() != graphs * family.n_nodes()
            || edge_attributes.rows() != graphs * family.n_joints()
        {
            return Err(input_err(
                "morphology batch",
                format!(
                    "{graphs} graphs of {} nodes and {} joints need {} node and {} edge rows, got {} and {}",
                    family.n_nodes(),
                    family.n_joints(),
                    graphs * family.n_nodes(),
                    graphs * family.n_joints(),
                    node_attributes.rows(),
                    edge_attributes.rows()
                ),
            ));
        }
        Ok(Self {
            family,
            graphs,
            node_attributes,
            edge_attributes,
        })
    }

    /// Packs static graphs of one family (same topology) in order.
    pub fn from_static_graphs(graphs: &[&StaticGraph]) -> Result<Self> {
        let first = graphs
            .first()
            .ok_or_else(|| input_err("morphology batch", "needs at least one graph"))?;
        let family = FamilyTopology::from_morph(first.topology())?;
        let (mut nodes, mut edges) = (Vec::new(), Vec::new());
        for (k, g) in graphs.iter().enumerate() {
            if g.topology() != first.topology() {
                return Err(input_err(
                    format!("morphology batch graph {k}"),
                    "topology differs from graph 0 (one family per batch)",
                ));
            }
            nodes.extend_from_slice(g.node_attrs());
            edges.extend_from_slice(g.edge_attrs());
        }
        let (n, e) = (
            family.n_nodes() * graphs.len(),
            family.n_joints() * graphs.len(),
        );
        let pv = nodes.len() / n.max(1);
        let pe = edges.len() / e.max(1);
        Self::new(
            family,
            graphs.len(),
            Tensor::from_vec(n, pv, nodes)?,
            Tensor::from_vec(e, pe, edges)?,
        )
    }

    /// The static side of every segment of a [`SegmentBatch`] (segment b is graph b).
    pub fn of_segments(batch: &SegmentBatch) -> Result<Self> {
        let graphs: Vec<&StaticGraph> = batch
            .segment_graph()
            .iter()
            .map(|&k| &batch.statics()[k])
            .collect();
        Self::from_static_graphs(&graphs)
    }

    /// Each graph repeated `k` times consecutively.
    pub fn repeat(&self, k: usize) -> Self {
        Self {
            family: self.family.clone(),
            graphs: self.graphs * k,
            node_attributes: repeat_blocks(&self.node_attributes, self.graphs, k),
            edge_attributes: repeat_blocks(&self.edge_attributes, self.graphs, k),
        }
    }

    /// The family topology.
    pub fn family(&self) -> &FamilyTopology {
        &self.family
    }

    /// Number of graphs G.
    pub fn graphs(&self) -> usize {
        self.graphs
    }

    /// p^v, G·N × P_v.
    pub fn node_attributes(&self) -> &Tensor {
        &self.node_attributes
    }

    /// p^e, G·E × P_e.
    pub fn edge_attributes(&self) -> &Tensor {
        &self.edge_attributes
    }
}

/// One observation of every graph of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct ObservationBatch {
    /// Dynamic node features x^v (G·N × node_dynamic).
    pub node_features: Tensor,
    /// Joint positions and velocities `[q, q̇]` (G·E × 2).
    pub joint_state: Tensor,
    /// The gymnasium observation vectors (G × obs_dim), for models on flat vectors.
    pub flat: Option<Tensor>,
}

impl ObservationBatch {
    /// Observation `step` (0..=H) of every segment of `batch`.
    pub fn of_segments(batch: &SegmentBatch, step: usize) -> Result<Self> {
        if step > batch.horizon() {
            return Err(input_err(
                "observation step",
                format!("{step} outside 0..={}", batch.horizon()),
            ));
        }
        let t = batch.topology();
        let (nn, ne, b, od) = (
            t.num_nodes(),
            t.num_edges(),
            batch.batch_size(),
            batch.obs_dim(),
        );
        let nd = batch.node_features().len() / ((batch.horizon() + 1) * nn).max(1);
        let nodes = &batch.node_features()[step * nn * nd..(step + 1) * nn * nd];
        let joints = &batch.edge_state()[step * ne * 2..(step + 1) * ne * 2];
        let flat = &batch.observations()[step * b * od..(step + 1) * b * od];
        Ok(Self {
            node_features: Tensor::from_slice(nn, nd, nodes)?,
            joint_state: Tensor::from_slice(ne, 2, joints)?,
            flat: Some(Tensor::from_slice(b, od, flat)?),
        })
    }
}

/// A batch of latent states: the tokens and the joint state `[q, q̇]` the next transition
/// reads on the edges: the encoded observation's, kept through the rollout (reference
/// workload), or decoded from the tokens at each step ([`crate::config::RolloutEdgeFeatures`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Latent {
    /// Number of graphs G.
    pub graphs: usize,
    /// Body tokens (G·N × d) for graph models, one row per graph for flat models.
    pub tokens: Tensor,
    /// Standardized `[q, q̇]` per joint edge (G·E × 2).
    pub joint_state: Tensor,
}

impl Latent {
    /// Each graph's latent repeated `k` times consecutively (planning candidates).
    pub fn repeat(&self, k: usize) -> Self {
        Self {
            graphs: self.graphs * k,
            tokens: repeat_blocks(&self.tokens, self.graphs, k),
            joint_state: repeat_blocks(&self.joint_state, self.graphs, k),
        }
    }
}

/// What a model precomputed from a [`MorphologyBatch`]: the batch and per-graph tensors
/// (each with a multiple of G rows).
#[derive(Clone, Debug, PartialEq)]
pub struct MorphologyContext {
    morphology: MorphologyBatch,
    cache: Vec<Tensor>,
}

impl MorphologyContext {
    /// A context of `morphology` with model-specific per-graph tensors.
    pub fn new(morphology: MorphologyBatch, cache: Vec<Tensor>) -> Self {
        Self { morphology, cache }
    }

    /// The static side.
    pub fn morphology(&self) -> &MorphologyBatch {
        &self.morphology
    }

    /// The precomputed tensors.
    pub fn cache(&self) -> &[Tensor] {
        &self.cache
    }

    /// Number of graphs G.
    pub fn graphs(&self) -> usize {
        self.morphology.graphs
    }

    /// Each graph repeated `k` times: the planner prepares one graph and repeats it over its
    /// candidates without rerunning the morphology encoder.
    pub fn repeat(&self, k: usize) -> Self {
        let g = self.graphs();
        Self {
            morphology: self.morphology.repeat(k),
            cache: self.cache.iter().map(|t| repeat_blocks(t, g, k)).collect(),
        }
    }
}

/// The edge-wise policy's pre-tanh Gaussian per actuator.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyOutput {
    /// μ (G × A); the mean action is tanh(μ).
    pub mean: Tensor,
    /// log σ (G × A).
    pub log_std: Tensor,
}

/// The interface every world model implements (GraphOp-WM and the baselines).
///
/// A batch is `G` graphs of one family. [`WorldModel::prepare`] turns their static side into
/// a [`MorphologyContext`] (GraphOp-WM runs G_ψ and the QR there, once); the planner prepares
/// one graph per episode and [`MorphologyContext::repeat`]s it over its candidates, so the
/// morphology encoder never runs inside the planning loop. Every model standardizes what it
/// reads with its train-only statistics ([`Normalization`](crate::Normalization)) inside `prepare` and
/// `encode` (a context and a latent hold standardized values) and `decode` returns raw
/// gymnasium units. Latents are host tensors; every
/// call runs on a no-grad tape. Actions are `G × A` (one row of actuator commands per graph).
pub trait WorldModel {
    /// Short name (`graphop`, `mlp`, …).
    fn name(&self) -> &str;

    /// Number of trained scalar parameters.
    fn num_parameters(&self) -> usize;

    /// Precomputes what the model needs from the static side of a batch.
    fn prepare(&mut self, morphology: &MorphologyBatch) -> Result<MorphologyContext>;

    /// Encodes one observation per graph.
    fn encode(&mut self, ctx: &MorphologyContext, obs: &ObservationBatch) -> Result<Latent>;

    /// The next latent under per-actuator actions (G × A).
    fn next(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Latent>;

    /// Predicted reward r̂(z, a) (G × 1).
    fn reward(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor>;

    /// State value V(z) (G × 1).
    fn value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor>;

    /// Target state value V̄(z) (G × 1): the terminal value of the planning objective.
    fn target_value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor>;

    /// Action values of every ensemble member (G × members).
    fn q(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor>;

    /// The policy prior's Gaussian per actuator.
    fn policy(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<PolicyOutput>;

    /// The latent decoded to the gymnasium observation layout (G × obs_dim).
    fn decode(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor>;

    /// Reward and next latent in one call (the planner's inner step).
    fn step(
        &mut self,
        ctx: &MorphologyContext,
        z: &Latent,
        actions: &Tensor,
    ) -> Result<(Latent, Tensor)> {
        let r = self.reward(ctx, z, actions)?;
        Ok((self.next(ctx, z, actions)?, r))
    }
}

/// Cache layout of GraphOp-WM's [`MorphologyContext`].
const CACHE_D: usize = 0;
const CACHE_W: usize = 1;
const CACHE_U: usize = 2;
const CACHE_S: usize = 3;
const CACHE_P_ACT: usize = 4;

/// Tape-side view of a prepared context and a latent.
struct Bound {
    topo: PackedTopology,
    factors: OperatorFactors,
    statics: StaticInput,
    p_act: Var,
    z: Var,
    joint_state: Var,
}

/// What [`GraphOpWm::action_heads_input`] binds for the reward and Q heads.
struct ActionHeadsInput {
    bound: Bound,
    g: Var,
    ze: Var,
    a: Var,
}

impl GraphOpWm {
    fn check_actions(ctx: &MorphologyContext, actions: &Tensor) -> Result<()> {
        let (g, a) = (ctx.graphs(), ctx.morphology.family.n_actuators());
        if actions.shape() != (g, a) {
            return Err(input_err(
                "actions",
                format!(
                    "expected [{g} x {a}], got [{} x {}]",
                    actions.rows(),
                    actions.cols()
                ),
            ));
        }
        Ok(())
    }

    /// Registers the batch of `ctx` and the latent `z` on `tape`, borrowing every tensor
    /// (the tape outlives neither): nothing is copied per planning step.
    fn bind<'t>(
        &self,
        tape: &mut Tape<'t>,
        ctx: &'t MorphologyContext,
        z: &'t Latent,
    ) -> Result<Bound> {
        let m = &ctx.morphology;
        if z.graphs != m.graphs || ctx.cache.len() != 5 {
            return Err(input_err(
                "latent",
                format!(
                    "{} graphs for a context of {} (or a context of another model)",
                    z.graphs, m.graphs
                ),
            ));
        }
        let topo =
            PackedTopology::register(tape, &m.family, m.graphs, self.config().dims.body_types)?;
        let np = tape.constant_ref(&m.node_attributes);
        let ep = tape.constant_ref(&m.edge_attributes);
        let dims = &self.config().dims;
        let statics = StaticInput::new(topo, np, ep, dims.node_static, dims.edge_static)?;
        let c = &ctx.cache;
        let factors = OperatorFactors {
            d: tape.constant_ref(&c[CACHE_D]),
            w: tape.constant_ref(&c[CACHE_W]),
            u: tape.constant_ref(&c[CACHE_U]),
            s: tape.constant_ref(&c[CACHE_S]),
        };
        let p_act = tape.constant_ref(&c[CACHE_P_ACT]);
        let zv = tape.constant_ref(&z.tokens);
        let joint_state = tape.constant_ref(&z.joint_state);
        Ok(Bound {
            topo,
            factors,
            statics,
            p_act,
            z: zv,
            joint_state,
        })
    }

    /// Runs `f` on a no-grad tape over this model's parameters with `ctx` and `z` bound on
    /// it ([`GraphOpWm::bind`]).
    fn no_grad_bound<T>(
        &mut self,
        ctx: &MorphologyContext,
        z: &Latent,
        f: impl FnOnce(&Self, &mut Tape<'_>, Bound) -> Result<T>,
    ) -> Result<T> {
        self.with_scratch(|model, ws| {
            let mut tape = Tape::no_grad(model.params(), ws);
            let b = model.bind(&mut tape, ctx, z)?;
            f(model, &mut tape, b)
        })
    }

    /// Runs `f` on a no-grad tape over this model's parameters.
    fn no_grad<T>(&mut self, f: impl FnOnce(&Self, &mut Tape<'_>) -> Result<T>) -> Result<T> {
        self.with_scratch(|model, ws| f(model, &mut Tape::no_grad(model.params(), ws)))
    }

    /// Runs `f` with the model's scratch workspace lent out, and puts it back.
    fn with_scratch<T>(
        &mut self,
        f: impl FnOnce(&Self, &mut graphop_tensor::Workspace) -> Result<T>,
    ) -> Result<T> {
        let mut ws = std::mem::take(&mut self.scratch.0);
        let out = f(self, &mut ws);
        self.scratch.0 = ws;
        out
    }

    /// The inputs shared by the action-conditioned heads (reward and Q): the bound batch,
    /// the readout `g` of the latent, the actuator-edge embedding `z_e` and the actions as a
    /// column.
    fn action_heads_input(
        &self,
        tape: &mut Tape<'_>,
        bound: Bound,
        actions: &Tensor,
    ) -> Result<ActionHeadsInput> {
        let a = Self::action_column(tape, actions)?;
        let g = self.heads.readout.forward(tape, &bound.topo, bound.z)?.g;
        let ze = self.heads.edge_embedding.forward(
            tape,
            &bound.topo,
            bound.z,
            bound.p_act,
            ParamMode::Train,
        )?;
        Ok(ActionHeadsInput { bound, g, ze, a })
    }

    /// Eq. (graph_transition) of the bound latent under `actions` (edge features [q, q̇, a];
    /// the statics reach the basis only under the leak ablation): the bound batch, the action
    /// column and the transition.
    fn bound_transition(
        &self,
        tape: &mut Tape<'_>,
        b: Bound,
        actions: &Tensor,
    ) -> Result<(Bound, Var, Transition)> {
        let a = Self::action_column(tape, actions)?;
        let ex = edge_features_with_actions(tape, &b.topo, b.joint_state, a)?;
        let x = DynamicEdges::new(b.topo, ex)?;
        let leak = self
            .config()
            .ablation
            .leak_static_into_basis
            .then_some(&b.statics);
        let t = self.transition(tape, b.z, &x, &b.factors, leak)?;
        Ok((b, a, t))
    }

    fn action_column(tape: &mut Tape<'_>, actions: &Tensor) -> Result<Var> {
        tape.constant_from(actions.len(), 1, actions.data())
            .map_err(Into::into)
    }
}

impl WorldModel for GraphOpWm {
    fn name(&self) -> &str {
        "graphop"
    }

    fn num_parameters(&self) -> usize {
        self.trained_params()
            .iter()
            .map(|&id| self.params().get(id).len())
            .sum()
    }

    fn prepare(&mut self, morphology: &MorphologyBatch) -> Result<MorphologyContext> {
        let morphology = &self.normalization.morphology(self.params(), morphology)?;
        let cache = self.no_grad(|m, tape| {
            let dims = &m.config().dims;
            let topo = PackedTopology::register(
                tape,
                &morphology.family,
                morphology.graphs,
                dims.body_types,
            )?;
            let np = tape.constant(&morphology.node_attributes);
            let ep = tape.constant(&morphology.edge_attributes);
            let statics = StaticInput::new(topo, np, ep, dims.node_static, dims.edge_static)?;
            let f = m.operator_factors(tape, &statics)?;
            let p_act = m.actuator_attributes(tape, &statics)?;
            Ok(vec![
                tape.to_tensor(f.d),
                tape.to_tensor(f.w),
                tape.to_tensor(f.u),
                tape.to_tensor(f.s),
                tape.to_tensor(p_act),
            ])
        })?;
        Ok(MorphologyContext::new(morphology.clone(), cache))
    }

    fn encode(&mut self, ctx: &MorphologyContext, obs: &ObservationBatch) -> Result<Latent> {
        let m = &ctx.morphology;
        let obs = &self.normalization.observation_batch(self.params(), obs)?;
        let tokens = self.no_grad(|model, tape| {
            let dims = &model.config().dims;
            let topo = PackedTopology::register(tape, &m.family, m.graphs, dims.body_types)?;
            let nx = tape.constant(&obs.node_features);
            let js = tape.constant(&obs.joint_state);
            let zero = tape.full(topo.actuator_rows(), 1, 0.0);
            let ex = edge_features_with_actions(tape, &topo, js, zero)?;
            let x = DynamicInput::new(topo, nx, ex, dims.node_dynamic)?;
            let z = model.encode_tokens(tape, &x)?;
            Ok(tape.to_tensor(z))
        })?;
        Ok(Latent {
            graphs: m.graphs,
            tokens,
            joint_state: obs.joint_state.clone(),
        })
    }

    fn next(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Latent> {
        Self::check_actions(ctx, actions)?;
        let (tokens, joint_state) = self.no_grad_bound(ctx, z, |model, tape, b| {
            let (b, _, t) = model.bound_transition(tape, b, actions)?;
            let js = model.rollout_joint_state(tape, &b.topo, t.z_next, b.joint_state)?;
            Ok((tape.to_tensor(t.z_next), tape.to_tensor(js)))
        })?;
        Ok(Latent {
            graphs: z.graphs,
            tokens,
            joint_state,
        })
    }

    fn reward(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor> {
        Self::check_actions(ctx, actions)?;
        self.no_grad_bound(ctx, z, |model, tape, b| {
            let h = model.action_heads_input(tape, b, actions)?;
            let rew = model
                .heads
                .reward
                .forward(tape, &h.bound.topo, h.g, h.bound.z, h.ze, h.a)?;
            Ok(tape.to_tensor(rew))
        })
    }

    fn value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        self.no_grad_bound(ctx, z, |model, tape, b| {
            let r = model.heads.readout.forward(tape, &b.topo, b.z)?;
            let v = model.heads.value.forward(tape, r.g, ParamMode::Train)?;
            Ok(tape.to_tensor(v))
        })
    }

    fn target_value(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        self.no_grad_bound(ctx, z, |model, tape, b| {
            let r = model.heads.readout.forward(tape, &b.topo, b.z)?;
            let v = model
                .heads
                .value_target
                .forward(tape, r.g, ParamMode::Train)?;
            Ok(tape.to_tensor(v))
        })
    }

    fn q(&mut self, ctx: &MorphologyContext, z: &Latent, actions: &Tensor) -> Result<Tensor> {
        Self::check_actions(ctx, actions)?;
        self.no_grad_bound(ctx, z, |model, tape, b| {
            let h = model.action_heads_input(tape, b, actions)?;
            let qs = model
                .heads
                .q
                .iter()
                .map(|q| q.forward(tape, &h.bound.topo, h.g, h.ze, h.a, ParamMode::Train))
                .collect::<Result<Vec<_>>>()?;
            let all = tape.concat_cols(&qs)?;
            Ok(tape.to_tensor(all))
        })
    }

    fn policy(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<PolicyOutput> {
        let g = z.graphs;
        self.no_grad_bound(ctx, z, |model, tape, b| {
            let r = model.heads.readout.forward(tape, &b.topo, b.z)?;
            let p = model
                .heads
                .policy
                .forward(tape, &b.topo, b.z, b.p_act, r.g)?;
            let a = b.topo.actuators;
            Ok(PolicyOutput {
                mean: Tensor::from_slice(g, a, tape.value(p.mean))?,
                log_std: Tensor::from_slice(g, a, tape.value(p.log_std))?,
            })
        })
    }

    /// One tape for both: the readout of Z_t feeds the gate g_s and the reward head.
    fn step(
        &mut self,
        ctx: &MorphologyContext,
        z: &Latent,
        actions: &Tensor,
    ) -> Result<(Latent, Tensor)> {
        Self::check_actions(ctx, actions)?;
        let (tokens, r) = self.no_grad_bound(ctx, z, |model, tape, b| {
            let (b, a, t) = model.bound_transition(tape, b, actions)?;
            let ze = model.heads.edge_embedding.forward(
                tape,
                &b.topo,
                b.z,
                b.p_act,
                ParamMode::Train,
            )?;
            let rew = model
                .heads
                .reward
                .forward(tape, &b.topo, t.readout.g, b.z, ze, a)?;
            let js = model.rollout_joint_state(tape, &b.topo, t.z_next, b.joint_state)?;
            Ok((
                (tape.to_tensor(t.z_next), tape.to_tensor(js)),
                tape.to_tensor(rew),
            ))
        })?;
        let (tokens, joint_state) = tokens;
        let next = Latent {
            graphs: z.graphs,
            tokens,
            joint_state,
        };
        Ok((next, r))
    }

    fn decode(&mut self, ctx: &MorphologyContext, z: &Latent) -> Result<Tensor> {
        let o = self.no_grad_bound(ctx, z, |model, tape, b| {
            let o = model.heads.decoder.forward(tape, &b.topo, b.z)?;
            Ok(tape.to_tensor(o))
        })?;
        self.normalization
            .denormalize_observations(self.params(), &o)
    }
}

impl FamilyTopology {
    /// The family topology of a graphop-morph [`graphop_morph::Topology`].
    pub fn from_morph(t: &graphop_morph::Topology) -> Result<Self> {
        Self::new(
            t.num_nodes(),
            t.root(),
            t.node_type().to_vec(),
            t.edges().to_vec(),
            t.actuator_edges().to_vec(),
        )?
        .with_welds(t.welds().to_vec())
    }

    /// The common topology of every graph of a packed [`GraphBatch`]; errors when the graphs
    /// differ (GraphOp-WM batches one family at a time).
    pub fn of_graph_batch(b: &GraphBatch) -> Result<Self> {
        let g = b.num_graphs();
        if g == 0 {
            return Err(input_err("graph batch", "empty"));
        }
        let (no, eo, ao) = (b.node_offsets(), b.edge_offsets(), b.actuator_offsets());
        let local = |k: usize| -> Result<Self> {
            let n0 = no[k];
            let edges = (eo[k]..eo[k + 1])
                .map(|e| (b.edge_parent()[e] - n0, b.edge_child()[e] - n0))
                .collect();
            let acts = (ao[k]..ao[k + 1])
                .map(|a| b.actuator_edge()[a] - eo[k])
                .collect();
            Self::new(
                no[k + 1] - n0,
                b.root()[k] - n0,
                b.node_type()[n0..no[k + 1]].to_vec(),
                edges,
                acts,
            )
        };
        let first = local(0)?;
        for k in 1..g {
            if local(k)? != first {
                return Err(input_err(
                    format!("graph batch graph {k}"),
                    "topology differs from graph 0 (one family per batch)",
                ));
            }
        }
        Ok(first)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{RolloutEdgeFeatures, WmConfig};
    use crate::loss::{LossOptions, TrainingBatch, total_loss};
    use crate::testutil::uniform;
    use graphop_morph::{EDGE_STATIC_DIM, NODE_DYNAMIC_DIM, NODE_STATIC_DIM, Segment, Topology};
    use graphop_tensor::Workspace;

    fn hopper_morphologies(cfg: &WmConfig, graphs: usize, seed: u64) -> MorphologyBatch {
        let f = FamilyTopology::hopper();
        let (n, e) = (f.n_nodes(), f.n_joints());
        MorphologyBatch::new(
            f,
            graphs,
            uniform(graphs * n, cfg.dims.node_static, seed),
            uniform(graphs * e, cfg.dims.edge_static, seed + 1),
        )
        .unwrap()
    }

    fn observations(cfg: &WmConfig, graphs: usize, seed: u64) -> ObservationBatch {
        ObservationBatch {
            node_features: uniform(graphs * 4, cfg.dims.node_dynamic, seed),
            joint_state: uniform(graphs * 3, 2, seed + 1),
            flat: None,
        }
    }

    #[test]
    fn a_prepared_context_repeated_over_candidates_matches_preparing_every_copy() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 2).unwrap();
        let one = hopper_morphologies(&cfg, 1, 3);
        let single = model.prepare(&one).unwrap();
        let z = model
            .encode(&single, &observations(&cfg, 1, 5))
            .unwrap()
            .repeat(6);
        let ctx = single.repeat(6);
        let fresh = model.prepare(&one.repeat(6)).unwrap();
        let actions = uniform(6, 3, 8);
        let a = model.next(&ctx, &z, &actions).unwrap();
        let b = model.next(&fresh, &z, &actions).unwrap();
        for (x, y) in a.tokens.data().iter().zip(b.tokens.data()) {
            assert!((x - y).abs() < 1e-6);
        }
        // Distinct actions give distinct candidates; the latent keeps its joint state.
        assert_ne!(a.tokens.row(0), a.tokens.row(4));
        assert_eq!(a.joint_state, z.joint_state);
    }

    /// One latent step of a fresh `cfg` model on Hopper graphs: `(z, next)`.
    fn one_step(cfg: &WmConfig, statics_seed: u64) -> (Latent, Latent) {
        let mut model = GraphOpWm::new(cfg.clone(), 2).unwrap();
        let ctx = model
            .prepare(&hopper_morphologies(cfg, 2, statics_seed))
            .unwrap();
        let z = model.encode(&ctx, &observations(cfg, 2, 5)).unwrap();
        let next = model.next(&ctx, &z, &uniform(2, 3, 8)).unwrap();
        let (step, _) = model.step(&ctx, &z, &uniform(2, 3, 8)).unwrap();
        assert_eq!(step, next, "step and next agree in every mode");
        (z, next)
    }

    #[test]
    fn decoded_rollouts_read_the_joint_state_decoded_from_the_latent() {
        let cfg = WmConfig {
            rollout_edge_features: RolloutEdgeFeatures::Decoded,
            ..WmConfig::tiny()
        };
        let (z, next) = one_step(&cfg, 3);
        assert_ne!(next.joint_state, z.joint_state);
        // The decoder's joint columns of Ẑ_1 (untrained statistics: identity map).
        let mut model = GraphOpWm::new(cfg.clone(), 2).unwrap();
        let ctx = model.prepare(&hopper_morphologies(&cfg, 2, 3)).unwrap();
        let decoded = model.decode(&ctx, &next).unwrap();
        let e = 3;
        for g in 0..2 {
            for j in 0..e {
                let q = decoded.row(g).unwrap()[cfg.dims.root_qpos + j];
                let qd = decoded.row(g).unwrap()[cfg.dims.root_qpos + e + cfg.dims.root_qvel + j];
                let js = next.joint_state.row(g * e + j).unwrap();
                assert!((q - js[0]).abs() < 1e-5 && (qd - js[1]).abs() < 1e-5);
            }
        }
        let (frozen_z, frozen_next) = one_step(&WmConfig::tiny(), 3);
        assert_eq!(frozen_next.joint_state, frozen_z.joint_state);
    }

    /// A weld (here Hopper's thigh edge, unactuated) has no observation columns and, in
    /// decoded rollouts, keeps its observed joint state.
    #[test]
    fn welds_have_no_observation_columns_and_keep_their_joint_state() {
        let cfg = WmConfig {
            rollout_edge_features: RolloutEdgeFeatures::Decoded,
            ..WmConfig::tiny()
        };
        let family = FamilyTopology::new(
            4,
            0,
            vec![0, 1, 2, 3],
            vec![(0, 1), (1, 2), (2, 3)],
            vec![1, 2],
        )
        .unwrap()
        .with_welds(vec![0])
        .unwrap();
        assert_eq!(family.dof_edges(), [1, 2]);
        let morph = MorphologyBatch::new(
            family,
            2,
            uniform(8, cfg.dims.node_static, 1),
            uniform(6, cfg.dims.edge_static, 2),
        )
        .unwrap();
        let mut model = GraphOpWm::new(cfg.clone(), 2).unwrap();
        let ctx = model.prepare(&morph).unwrap();
        let z = model.encode(&ctx, &observations(&cfg, 2, 5)).unwrap();
        let next = model.next(&ctx, &z, &uniform(2, 2, 8)).unwrap();
        let decoded = model.decode(&ctx, &next).unwrap();
        assert_eq!(decoded.cols(), cfg.observation_dim(2));
        for g in 0..2 {
            let weld = 3 * g;
            assert_eq!(next.joint_state.row(weld), z.joint_state.row(weld));
            assert_ne!(next.joint_state.row(weld + 1), z.joint_state.row(weld + 1));
        }
        let err = FamilyTopology::hopper().with_welds(vec![1]).unwrap_err();
        assert!(err.to_string().contains("actuator"), "{err}");
    }

    #[test]
    fn without_the_operator_the_transition_is_the_basis_alone() {
        let mut cfg = WmConfig::tiny();
        cfg.ablation.no_operator = true;
        let model = GraphOpWm::new(cfg.clone(), 2).unwrap();
        let batch = crate::testutil::training_batch(&cfg, 2, 1, 4);
        let mut ws = Workspace::new();
        let mut tape = graphop_tensor::Tape::no_grad(model.params(), &mut ws);
        let out = total_loss(&model, &mut tape, &batch, None, &LossOptions::default()).unwrap();
        // A ≡ I: ‖A B̄‖ = ‖B̄‖.
        assert!(
            (out.terms.operator.gain - 1.0).abs() < 1e-5,
            "{:?}",
            out.terms.operator
        );
        let full = GraphOpWm::new(WmConfig::tiny(), 2).unwrap();
        let mut ws = Workspace::new();
        let mut tape = graphop_tensor::Tape::no_grad(full.params(), &mut ws);
        let out = total_loss(&full, &mut tape, &batch, None, &LossOptions::default()).unwrap();
        assert!(
            (out.terms.operator.gain - 1.0).abs() > 1e-4,
            "{:?}",
            out.terms.operator
        );
        assert!(out.terms.operator.gate_d > 0.0 && out.terms.operator.gate_d < 1.0);
    }

    #[test]
    fn a_blind_operator_does_not_see_the_morphology() {
        let mut blind = WmConfig::tiny();
        blind.ablation.blind_operator = true;
        let (_, a) = one_step(&blind, 3);
        let (_, b) = one_step(&blind, 30);
        assert_eq!(a, b, "other static attributes, same prediction");
        let (_, c) = one_step(&WmConfig::tiny(), 3);
        let (_, d) = one_step(&WmConfig::tiny(), 30);
        assert_ne!(c, d);
    }

    #[test]
    fn the_encoder_without_simnorm_is_not_on_the_simplex() {
        let group_sums = |cfg: &WmConfig| -> Vec<f32> {
            let (z, _) = one_step(cfg, 3);
            z.tokens
                .data()
                .chunks(cfg.simnorm_group)
                .map(|c| c.iter().sum())
                .collect()
        };
        assert!(
            group_sums(&WmConfig::tiny())
                .iter()
                .all(|s| (s - 1.0).abs() < 1e-5)
        );
        let mut raw = WmConfig::tiny();
        raw.ablation.encoder_no_simnorm = true;
        assert!(group_sums(&raw).iter().any(|s| (s - 1.0).abs() > 1e-3));
    }

    #[test]
    fn planner_sized_batches_run_on_every_head() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 2).unwrap();
        let ctx = model.prepare(&hopper_morphologies(&cfg, 1, 3)).unwrap();
        let z = model.encode(&ctx, &observations(&cfg, 1, 5)).unwrap();
        let (ctx, z) = (ctx.repeat(512), z.repeat(512));
        let mut actions = uniform(512, 3, 9);
        actions.data_mut()[3..6].copy_from_slice(&[0.1, -0.2, 0.3]);
        actions.data_mut()[6..9].copy_from_slice(&[0.1, -0.2, 0.3]);
        let (next, r) = model.step(&ctx, &z, &actions).unwrap();
        assert_eq!(
            next,
            model.next(&ctx, &z, &actions).unwrap(),
            "the fused step equals next"
        );
        assert_eq!(r, model.reward(&ctx, &z, &actions).unwrap(), "and reward");
        assert_eq!(next.tokens.shape(), (512 * 4, cfg.latent_dim));
        assert_eq!(r.shape(), (512, 1));
        let d = cfg.latent_dim;
        assert_eq!(
            next.tokens.data()[4 * d..8 * d],
            next.tokens.data()[8 * d..12 * d],
            "equal actions, equal candidates"
        );
        assert_eq!(model.value(&ctx, &next).unwrap().shape(), (512, 1));
        assert_eq!(
            model.target_value(&ctx, &next).unwrap(),
            model.value(&ctx, &next).unwrap(),
            "V̄ starts as a copy of V"
        );
        assert_eq!(
            model.q(&ctx, &next, &actions).unwrap().shape(),
            (512, cfg.q_ensemble)
        );
        let pi = model.policy(&ctx, &next).unwrap();
        assert_eq!(pi.mean.shape(), (512, 3));
        assert!(
            pi.log_std
                .data()
                .iter()
                .all(|&s| (cfg.log_std_min..=cfg.log_std_max).contains(&s))
        );
        assert_eq!(
            model.decode(&ctx, &next).unwrap().shape(),
            (512, 11),
            "Hopper's gymnasium observation"
        );
        let err = model
            .next(&ctx, &z, &uniform(512, 2, 1))
            .unwrap_err()
            .to_string();
        assert_eq!(err, "actions: expected [512 x 3], got [512 x 2]");
    }

    #[test]
    fn segment_batches_of_graphop_morph_train_the_model() {
        let cfg = WmConfig {
            dims: crate::config::FeatureDims::morph_schema(4),
            ..WmConfig::tiny()
        };
        let mut model = GraphOpWm::new(cfg.clone(), 2).unwrap();
        let topo = Topology::new(
            4,
            vec![(0, 1), (1, 2), (2, 3)],
            vec![0, 1, 2],
            0,
            vec![0, 1, 2, 3],
            4,
        )
        .unwrap();
        let statics: Vec<StaticGraph> = (0..2)
            .map(|k| {
                StaticGraph::new(
                    topo.clone(),
                    uniform(4, NODE_STATIC_DIM, k).into_vec(),
                    uniform(3, EDGE_STATIC_DIM, k + 9).into_vec(),
                )
                .unwrap()
            })
            .collect();
        let h = 3;
        let segments: Vec<Segment> = (0..5)
            .map(|b| Segment {
                graph: b % 2,
                node_features: uniform(1, (h + 1) * 4 * NODE_DYNAMIC_DIM, 20 + b as u64).into_vec(),
                edge_state: uniform(1, (h + 1) * 3 * 2, 40 + b as u64).into_vec(),
                actions: uniform(1, h * 3, 60 + b as u64).into_vec(),
                rewards: vec![0.5; h],
                terminated: vec![false; h],
                healthy: vec![true; h + 1],
                observations: uniform(1, (h + 1) * 11, 80 + b as u64).into_vec(),
            })
            .collect();
        let sb = SegmentBatch::from_segments(statics, &segments, h, 11).unwrap();
        let tb = TrainingBatch::from_segments(&sb).unwrap();
        assert_eq!((tb.graphs(), tb.horizon()), (5, 3));
        assert_eq!(
            tb.morphology.node_attributes().row(4).unwrap(),
            sb.statics()[1].node_attrs()[..NODE_STATIC_DIM]
                .to_vec()
                .as_slice()
        );
        let mut ws = Workspace::new();
        let mut tape = Tape::new(model.params(), &mut ws);
        let out = total_loss(&model, &mut tape, &tb, None, &LossOptions::default()).unwrap();
        assert!(out.terms.total.is_finite() && out.terms.dynamics > 0.0);
        drop(tape);
        // The trait path on the same data.
        let ctx = model
            .prepare(&MorphologyBatch::of_segments(&sb).unwrap())
            .unwrap();
        let z = model
            .encode(&ctx, &ObservationBatch::of_segments(&sb, 0).unwrap())
            .unwrap();
        assert_eq!(model.decode(&ctx, &z).unwrap().shape(), (5, 11));
    }
}
