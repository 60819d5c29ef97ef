//! The training objective, Eq. (total_loss):
//! `L = L_dyn + λ_r L_r + λ_Q L_Q + λ_V L_V + λ_pair L_pair + λ_op L_op`, plus the observation
//! anchor, the decoder loss and the TD-MPC2 policy loss, so that one backward pass trains
//! everything (the reference workload's training step, `docs/reference-workload.md`).
//!
//! - L_dyn: `Σ_h ρ^{h−1} (1/N) ‖Ẑ_{t+h} − Z^tar_{t+h}‖_F²` over a rollout from the encoding of
//!   the first observation; targets are encodings without gradient.
//! - Observation anchor and decoder: MSE of the observation head (x^v) on every latent of the
//!   rollout; the decoders (gymnasium layout) are anchored on increments (`decoder_loss`).
//! - Every input and target is standardized by the model's train-only statistics
//!   ([`Normalization`](crate::Normalization)) before the objective is recorded.
//! - L_r, L_V, L_Q on `Ẑ_0..H−1` with `y = r + γ(1 − d) V̄(g(Z^tar_{t+1}))`, weighted by ρ^h.
//! - L_op: `λ_d‖d_{m,t}‖² + λ_w‖w_{m,t}‖² + λ_s‖s_{m,t}‖₁` over the rollout, per graph.
//! - L_pair, Eq. (pair_loss): teacher-forced on encodings of both morphologies; one basis
//!   B̄ from the first morphology's state, two operators each with its own gates.
//! - Policy (TD-MPC2): on detached latents, `ρ^h mean(α |A| log N(u) − Q/S)` with Q, z_e and
//!   the readout read through detached parameters, so only π receives its gradient.

use crate::error::{Result, input_err};
use crate::graph_input::{
    DynamicEdges, DynamicInput, PackedTopology, StaticInput, edge_features_with_actions,
};
use crate::heads::{EdgePolicy, Heads};
use crate::model::{GraphOpWm, OperatorFactors};
use crate::nn::ParamMode;
use crate::operator::StructuredOperator;
use crate::world_model::MorphologyBatch;
use graphop_morph::SegmentBatch;
use graphop_tensor::{Tape, Tensor, Var};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Host tensors of `G` training segments of one family, `H + 1` observations each.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingBatch {
    /// Static side (segment b is graph b).
    pub morphology: MorphologyBatch,
    /// Dynamic node features of each observation (H + 1 tensors of G·N × node_dynamic).
    pub node_features: Vec<Tensor>,
    /// `[q, q̇]` of each observation (H + 1 tensors of G·E × 2).
    pub joint_state: Vec<Tensor>,
    /// Actions (H tensors of G·A × 1).
    pub actions: Vec<Tensor>,
    /// Rewards (H tensors of G × 1).
    pub rewards: Vec<Tensor>,
    /// Termination flags as 0 / 1 (H tensors of G × 1).
    pub terminated: Vec<Tensor>,
    /// Gymnasium observations (H + 1 tensors of G × obs_dim).
    pub observations: Vec<Tensor>,
}

impl TrainingBatch {
    /// Unpacks a [`SegmentBatch`] (all segments on one family).
    pub fn from_segments(b: &SegmentBatch) -> Result<Self> {
        let morphology = MorphologyBatch::of_segments(b)?;
        let h = b.horizon();
        let t = b.topology();
        let (nn, ne, na, g, od) = (
            t.num_nodes(),
            t.num_edges(),
            t.num_actuators(),
            b.batch_size(),
            b.obs_dim(),
        );
        let nd = b.node_features().len() / ((h + 1) * nn).max(1);
        let step = |v: &[f32], k: usize, rows: usize, cols: usize| {
            Tensor::from_slice(rows, cols, &v[k * rows * cols..(k + 1) * rows * cols])
        };
        let flags = |k: usize| -> Result<Tensor> {
            let v = b.terminated()[k * g..(k + 1) * g]
                .iter()
                .map(|&d| if d { 1.0 } else { 0.0 })
                .collect();
            Ok(Tensor::from_vec(g, 1, v)?)
        };
        Ok(Self {
            morphology,
            node_features: (0..=h)
                .map(|k| step(b.node_features(), k, nn, nd))
                .collect::<std::result::Result<_, _>>()?,
            joint_state: (0..=h)
                .map(|k| step(b.edge_state(), k, ne, 2))
                .collect::<std::result::Result<_, _>>()?,
            actions: (0..h)
                .map(|k| step(b.actions(), k, na, 1))
                .collect::<std::result::Result<_, _>>()?,
            rewards: (0..h)
                .map(|k| step(b.rewards(), k, g, 1))
                .collect::<std::result::Result<_, _>>()?,
            terminated: (0..h).map(flags).collect::<Result<_>>()?,
            observations: (0..=h)
                .map(|k| step(b.observations(), k, g, od))
                .collect::<std::result::Result<_, _>>()?,
        })
    }

    /// Horizon H.
    pub fn horizon(&self) -> usize {
        self.actions.len()
    }

    /// Number of segments G.
    pub fn graphs(&self) -> usize {
        self.morphology.graphs()
    }

    fn validate(&self, what: &str) -> Result<()> {
        let h = self.horizon();
        if h == 0 {
            return Err(input_err(what, "horizon must be at least 1"));
        }
        let lens = [
            self.node_features.len(),
            self.joint_state.len(),
            self.observations.len(),
        ];
        if lens.iter().any(|&l| l != h + 1) || self.rewards.len() != h || self.terminated.len() != h
        {
            return Err(input_err(
                what,
                format!("inconsistent step counts for horizon {h}"),
            ));
        }
        Ok(())
    }
}

/// Paired segments (Eq. pair_loss): segment b of `first` and of `second` share start pose and
/// actions on two morphologies of one family.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingPairs {
    /// The first morphology of each pair.
    pub first: TrainingBatch,
    /// The second morphology of each pair.
    pub second: TrainingBatch,
}

/// Scalars that are not learned: the policy-loss Q scale S and the noise seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossOptions {
    /// Running Q scale S of the policy loss (TD-MPC2's 5–95 % percentile range, ≥ 1).
    pub q_scale: f32,
    /// Seed of the policy's reparameterization noise.
    pub noise_seed: u64,
    /// Index of this batch's first segment in the batch whose noise stream it shares: a
    /// data-parallel shard (see [`TrainConfig::shards`](crate::trainer::TrainConfig::shards)) draws its segments' rows of the full
    /// batch's noise (0 for a whole batch).
    pub first_segment: usize,
}

impl Default for LossOptions {
    fn default() -> Self {
        Self {
            q_scale: 1.0,
            noise_seed: 0,
            first_segment: 0,
        }
    }
}

/// Value of every term of Eq. (total_loss), unweighted, after a forward pass.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossTerms {
    /// The weighted total.
    pub total: f32,
    /// L_dyn.
    pub dynamics: f32,
    /// Observation anchor.
    pub observation: f32,
    /// Decoder loss (gymnasium layout).
    pub decode: f32,
    /// L_r.
    pub reward: f32,
    /// L_V.
    pub value: f32,
    /// L_Q.
    pub q: f32,
    /// L_pair (0 without pairs).
    pub pair: f32,
    /// L_op (already combining λ_d, λ_w, λ_s).
    pub op: f32,
    /// Policy loss.
    pub policy: f32,
    /// How the operator acts at the first rollout step (zeros for models without one).
    pub operator: OperatorDiagnostics,
}

/// How the structured operator acts at the first step of a training rollout: is `A` near the
/// identity, and does `A B̄` have the size of the step it must predict? Means over the batch.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OperatorDiagnostics {
    /// Mean over nodes of `1 + d_{m,t,i}`, the diagonal of Eq. (structured_operator) without
    /// the graph and low-rank terms.
    pub one_plus_d_mean: f32,
    /// Standard deviation over nodes of `1 + d_{m,t,i}`.
    pub one_plus_d_std: f32,
    /// `‖A B̄‖_F / ‖Z_{t+1} − Z_t‖_F`: the predicted step's size against the target step's.
    pub step_ratio: f32,
    /// `‖A B̄‖_F / ‖B̄‖_F`: how much the operator scales the normalized basis.
    pub gain: f32,
    /// Mean `|tanh g_d|` (`Σ|d_{m,t}| / Σ|d_m|`): how open the node gates are.
    pub gate_d: f32,
    /// Mean `|tanh g_e|` (`Σ|w_{m,t}| / Σ|w_m|`).
    pub gate_w: f32,
    /// Mean `|tanh g_s|` (`Σ|s_{m,t}| / Σ|s_m|`).
    pub gate_s: f32,
}

impl OperatorDiagnostics {
    /// Adds `w` times `other`, field by field (the mean over equal shards).
    pub(crate) fn add_scaled(&mut self, other: &Self, w: f32) {
        self.one_plus_d_mean += w * other.one_plus_d_mean;
        self.one_plus_d_std += w * other.one_plus_d_std;
        self.step_ratio += w * other.step_ratio;
        self.gain += w * other.gain;
        self.gate_d += w * other.gate_d;
        self.gate_w += w * other.gate_w;
        self.gate_s += w * other.gate_s;
    }

    /// The diagnostics of one transition from `z` to `z_next` with basis `b_bar`, operator
    /// `op` (gated) and static factors `f`, against the target `z_target`.
    fn measure(
        tape: &Tape<'_>,
        (z, z_next, z_target, b_bar): (Var, Var, Var, Var),
        op: &StructuredOperator,
        f: &OperatorFactors,
    ) -> Self {
        let norm = |x: &[f32]| x.iter().map(|v| v * v).sum::<f32>().sqrt();
        let diff = |a: Var, b: Var| -> Vec<f32> {
            let (a, b) = (tape.value(a), tape.value(b));
            a.iter().zip(b).map(|(x, y)| x - y).collect()
        };
        let step = norm(&diff(z_next, z));
        let d = tape.value(op.d);
        let n = d.len().max(1) as f32;
        let mean = d.iter().map(|v| 1.0 + v).sum::<f32>() / n;
        let var = d.iter().map(|v| (1.0 + v - mean).powi(2)).sum::<f32>() / n;
        let ratio = |gated: Var, fixed: Var| {
            let abs_sum = |v: Var| tape.value(v).iter().map(|x| x.abs()).sum::<f32>();
            abs_sum(gated) / abs_sum(fixed).max(f32::MIN_POSITIVE)
        };
        Self {
            one_plus_d_mean: mean,
            one_plus_d_std: var.sqrt(),
            step_ratio: step / norm(&diff(z_target, z)).max(f32::MIN_POSITIVE),
            gain: step / norm(tape.value(b_bar)).max(f32::MIN_POSITIVE),
            gate_d: ratio(op.d, f.d),
            gate_w: ratio(op.w, f.w),
            gate_s: ratio(op.s, f.s),
        }
    }
}

/// The recorded total loss and its terms.
#[derive(Clone, Debug)]
pub struct LossOutput {
    /// The `1 × 1` total to call backward on.
    pub total: Var,
    /// Every term's value.
    pub terms: LossTerms,
    /// The ensemble-mean Q of the policy's actions at t = 0 (one per segment), for the
    /// trainer's running scale S.
    pub policy_q_t0: Vec<f32>,
}

/// The packed static side of a batch on a tape, with its operator factors.
struct Bound {
    topo: PackedTopology,
    statics: StaticInput,
    factors: OperatorFactors,
    p_act: Var,
}

fn bind(model: &GraphOpWm, tape: &mut Tape<'_>, m: &MorphologyBatch) -> Result<Bound> {
    let dims = &model.config().dims;
    let topo = PackedTopology::register(tape, m.family(), m.graphs(), dims.body_types)?;
    let np = tape.constant(m.node_attributes());
    let ep = tape.constant(m.edge_attributes());
    let statics = StaticInput::new(topo, np, ep, dims.node_static, dims.edge_static)?;
    let factors = model.operator_factors(tape, &statics)?;
    let p_act = model.actuator_attributes(tape, &statics)?;
    Ok(Bound {
        topo,
        statics,
        factors,
        p_act,
    })
}

/// Encodes observation `k` of `b` (edge features carry a = 0, as at decision time).
fn encode_step(
    model: &GraphOpWm,
    tape: &mut Tape<'_>,
    topo: &PackedTopology,
    b: &TrainingBatch,
    k: usize,
    mode: ParamMode,
) -> Result<Var> {
    let nx = tape.constant(&b.node_features[k]);
    let js = tape.constant(&b.joint_state[k]);
    let zero = tape.full(topo.actuator_rows(), 1, 0.0);
    let ex = edge_features_with_actions(tape, topo, js, zero)?;
    let x = DynamicInput::new(*topo, nx, ex, model.config().dims.node_dynamic)?;
    model.encoder.forward_mode(tape, &x, mode)
}

/// Rows of `parts` (all of one width) stacked into one constant, written in place on the tape.
fn stacked(tape: &mut Tape<'_>, parts: &[Tensor]) -> Result<Var> {
    let cols = parts.first().map_or(0, Tensor::cols);
    if let Some((k, p)) = parts.iter().enumerate().find(|(_, p)| p.cols() != cols) {
        return Err(input_err(
            format!("batch step {k}"),
            format!("{} columns where step 0 has {cols}", p.cols()),
        ));
    }
    let rows = parts.iter().map(Tensor::rows).sum();
    Ok(tape.constant_with(rows, cols, |buf| {
        let mut off = 0;
        for p in parts {
            buf[off..off + p.len()].copy_from_slice(p.data());
            off += p.len();
        }
    }))
}

/// Encodes observations `first..=last` of `b` in one call, on `(last − first + 1)·G` stacked
/// copies of the batch's graphs (the encoder reads no static attribute, so the copies need
/// only the topology): returns the stacked topology and the encoding of each observation.
fn encode_stacked(
    model: &GraphOpWm,
    tape: &mut Tape<'_>,
    b: &TrainingBatch,
    first: usize,
    last: usize,
    mode: ParamMode,
) -> Result<(PackedTopology, Var, Vec<Var>)> {
    let steps = last + 1 - first;
    let g = b.graphs();
    let dims = &model.config().dims;
    let topo = PackedTopology::register(tape, b.morphology.family(), steps * g, dims.body_types)?;
    let nx = stacked(tape, &b.node_features[first..=last])?;
    let js = stacked(tape, &b.joint_state[first..=last])?;
    let zero = tape.full(topo.actuator_rows(), 1, 0.0);
    let ex = edge_features_with_actions(tape, &topo, js, zero)?;
    let x = DynamicInput::new(topo, nx, ex, dims.node_dynamic)?;
    let z = model.encoder.forward_mode(tape, &x, mode)?;
    let per = g * topo.nodes;
    let each = (0..steps)
        .map(|k| Ok(tape.slice_rows(z, k * per, per)?))
        .collect::<Result<Vec<_>>>()?;
    Ok((topo, z, each))
}

/// The TD targets of [`td_targets`] from the stacked target encodings `z` (H·G graphs on
/// `topo`): one readout and one V̄ call for all H steps.
fn td_targets_stacked(
    heads: &Heads,
    gamma: f32,
    tape: &mut Tape<'_>,
    topo: &PackedTopology,
    batch: &TrainingBatch,
    z: Var,
) -> Result<Vec<Var>> {
    let (h, g) = (batch.horizon(), batch.graphs());
    let r = heads
        .readout
        .forward_mode(tape, topo, z, ParamMode::Detached)?;
    let v = heads.value_target.forward(tape, r.g, ParamMode::Detached)?;
    let rew = stacked(tape, &batch.rewards)?;
    let done = stacked(tape, &batch.terminated)?;
    let live = tape.scale(done, -gamma)?;
    let live = tape.add_scalar(live, gamma)?;
    let bootstrap = tape.mul(live, v)?;
    let y = tape.add(rew, bootstrap)?;
    (0..h).map(|k| Ok(tape.slice_rows(y, k * g, g)?)).collect()
}

/// `‖a − b‖_F² / (G·N)` over packed node rows: the per-graph `(1/N)‖·‖_F²` of L_dyn,
/// averaged over graphs.
fn per_node_sq(tape: &mut Tape<'_>, a: Var, b: Var) -> Result<Var> {
    let d = tape.sub(a, b)?;
    let sq = tape.square(d)?;
    let s = tape.sum(sq)?;
    Ok(tape.scale(s, 1.0 / a.rows().max(1) as f32)?)
}

/// Accumulates `w · x` into an optional running sum.
fn acc(tape: &mut Tape<'_>, sum: Option<Var>, x: Var, w: f32) -> Result<Option<Var>> {
    let wx = tape.scale(x, w)?;
    Ok(Some(match sum {
        Some(s) => tape.add(s, wx)?,
        None => wx,
    }))
}

fn value_of(tape: &Tape<'_>, v: Option<Var>) -> f32 {
    v.map_or(0.0, |v| tape.value(v)[0])
}

/// The one-basis, two-operator prediction of Eq. (pair_loss) at step `t`: returns
/// `(B̄, A_{m1} B̄, A_{m2} B̄, A_{m1}, A_{m2})` for encodings `z1`, `z2` of both morphologies.
#[allow(clippy::too_many_arguments)]
pub fn paired_deltas(
    model: &GraphOpWm,
    tape: &mut Tape<'_>,
    first: (&PackedTopology, &OperatorFactors, Var, Var),
    second: (&OperatorFactors, Var, Var),
    leak: Option<&StaticInput>,
) -> Result<(Var, Var, Var, StructuredOperator, StructuredOperator)> {
    let (topo, f1, z1, ex1) = first;
    let (f2, z2, ex2) = second;
    let e1 = DynamicEdges::new(*topo, ex1)?;
    let e2 = DynamicEdges::new(*topo, ex2)?;
    let b_bar = model.basis_bar(tape, z1, &e1, leak)?;
    let r1 = model.heads.readout.forward(tape, topo, z1)?;
    let r2 = model.heads.readout.forward(tape, topo, z2)?;
    let a1 = model.gated_operator(tape, z1, &e1, &r1, f1)?;
    let a2 = model.gated_operator(tape, z2, &e2, &r2, f2)?;
    let d1 = a1.apply(tape, topo, b_bar)?;
    let d2 = a2.apply(tape, topo, b_bar)?;
    Ok((b_bar, d1, d2, a1, a2))
}

/// Largest difference of the standardized start joint states `[q, q̇]` of a pair's two sides
/// that still counts as one aligned pose (the data carry the same f64 values on both sides;
/// this only absorbs rounding).
pub const ALIGNED_POSE_TOLERANCE: f32 = 1e-4;

/// Refuses pairs that do not start at the aligned pose: Eq. (pair_loss) applies one basis to
/// both operators, which is meaningful only where both variants share the dynamic state the
/// basis reads (joint angles, velocities and actions).
fn check_aligned(p1: &TrainingBatch, p2: &TrainingBatch) -> Result<()> {
    let (j1, j2) = (p1.joint_state[0].data(), p2.joint_state[0].data());
    let worst = j1
        .iter()
        .zip(j2)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    let finite = j1.iter().chain(j2).all(|v| v.is_finite());
    if j1.len() != j2.len() || !finite || worst > ALIGNED_POSE_TOLERANCE {
        return Err(input_err(
            "pairs",
            format!(
                "the two sides do not start at the aligned pose: start joint states differ by \
                 {worst} (tolerance {ALIGNED_POSE_TOLERANCE})"
            ),
        ));
    }
    if p1.actions != p2.actions {
        return Err(input_err(
            "pairs",
            "the two sides are not driven by the same actions",
        ));
    }
    Ok(())
}

/// Eq. (pair_loss) averaged over pairs and the transitions of the paired segments. The
/// rule: a paired segment is the first transition(s) after one aligned start (its length is
/// the data's `paired_segment_length`, 1 by default), so the basis B̄_t computed from the
/// first variant's state serves both operators where the two states coincide in joint space.
fn pair_loss(model: &GraphOpWm, tape: &mut Tape<'_>, pairs: &TrainingPairs) -> Result<Var> {
    let (p1, p2) = (&pairs.first, &pairs.second);
    p1.validate("pairs.first")?;
    p2.validate("pairs.second")?;
    if p1.morphology.family() != p2.morphology.family()
        || p1.graphs() != p2.graphs()
        || p1.horizon() != p2.horizon()
    {
        return Err(input_err(
            "pairs",
            "both sides must have the same family, size and horizon",
        ));
    }
    check_aligned(p1, p2)?;
    let b1 = bind(model, tape, &p1.morphology)?;
    let b2 = bind(model, tape, &p2.morphology)?;
    let h = p1.horizon();
    let (_, _, z1) =
        crate::flops::no_backward(|| encode_stacked(model, tape, p1, 0, h, ParamMode::Detached))?;
    let (_, _, z2) =
        crate::flops::no_backward(|| encode_stacked(model, tape, p2, 0, h, ParamMode::Detached))?;
    let leak = model
        .config()
        .ablation
        .leak_static_into_basis
        .then_some(&b1.statics);
    let mut sum = None;
    for t in 0..h {
        let a = tape.constant(&p1.actions[t]);
        let js1 = tape.constant(&p1.joint_state[t]);
        let js2 = tape.constant(&p2.joint_state[t]);
        let ex1 = edge_features_with_actions(tape, &b1.topo, js1, a)?;
        let ex2 = edge_features_with_actions(tape, &b2.topo, js2, a)?;
        let (_, d1, d2, _, _) = paired_deltas(
            model,
            tape,
            (&b1.topo, &b1.factors, z1[t], ex1),
            (&b2.factors, z2[t], ex2),
            leak,
        )?;
        let t1 = tape.sub(z1[t + 1], z1[t])?;
        let t2 = tape.sub(z2[t + 1], z2[t])?;
        let l1 = per_node_sq(tape, d1, t1)?;
        let l2 = per_node_sq(tape, d2, t2)?;
        let l = tape.add(l1, l2)?;
        sum = acc(tape, sum, l, 1.0 / h as f32)?;
    }
    Ok(sum.expect("horizon ≥ 1"))
}

/// The policy's reparameterization noise at rollout step `k`: `segments × per_segment`
/// standard normals, the rows of segments `first_segment..first_segment + segments` of one
/// stream per `(noise_seed, k)`, so that a shard of a batch draws what the whole batch
/// would have drawn for its segments.
pub(crate) fn policy_noise(
    opts: &LossOptions,
    k: usize,
    segments: usize,
    per_segment: usize,
) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.noise_seed.wrapping_add(k as u64));
    let skip = opts.first_segment * per_segment;
    let all = Tensor::normal(skip + segments * per_segment, 1, 1.0, &mut rng);
    Tensor::from_slice(segments, per_segment, &all.data()[skip..])
        .expect("the drawn tail fills its shape")
}

/// TD targets `y_h = r_h + γ(1 − d_h) V̄(g(Z^tar_{h+1}))` (constants) for targets `z_tar`.
pub(crate) fn td_targets(
    heads: &Heads,
    gamma: f32,
    tape: &mut Tape<'_>,
    topo: &PackedTopology,
    batch: &TrainingBatch,
    z_tar: &[Var],
) -> Result<Vec<Var>> {
    let mut y = Vec::with_capacity(z_tar.len());
    for (k, &zt) in z_tar.iter().enumerate() {
        let r = heads
            .readout
            .forward_mode(tape, topo, zt, ParamMode::Detached)?;
        let v = heads.value_target.forward(tape, r.g, ParamMode::Detached)?;
        let rew = tape.constant(&batch.rewards[k]);
        let done = tape.constant(&batch.terminated[k]);
        let live = tape.scale(done, -gamma)?;
        let live = tape.add_scalar(live, gamma)?;
        let bootstrap = tape.mul(live, v)?;
        y.push(tape.add(rew, bootstrap)?);
    }
    Ok(y)
}

/// A latent rollout of a graph model: `Ẑ_0..H` and the readouts `g_0..H−1` of `Ẑ_0..H−1`.
pub(crate) struct GraphRollout {
    pub latents: Vec<Var>,
    pub readouts: Vec<Var>,
}

/// The head terms of Eq. (total_loss) on a rollout (each `None` when absent).
pub(crate) struct HeadLosses {
    pub reward: Option<Var>,
    pub value: Option<Var>,
    pub q: Option<Var>,
    pub observation: Option<Var>,
    pub decode: Option<Var>,
    pub policy: Option<Var>,
    pub policy_q_t0: Vec<f32>,
}

/// The increment-anchored decoder loss on decoded latents `D_0..H` (standardized gymnasium
/// layout) of a standardized `batch`:
/// `(1/H) Σ_{h=1..H} mean(((D_h − D_0) − (o_h − o_0)) / (h·s))² + λ_abs (1/(H+1)) Σ_h mean(D_h − o_h)²`,
/// with `s` the per-column RMS of one-step increments in standardized units (`inc_scale`).
/// The increment term makes the decoder exact where the benchmark scores it — the change of
/// the observation predicted from the current one (`o_t + D(Ẑ_{t+h}) − D(Z_t)`) — instead of
/// flooring the error at the decoder's reconstruction error; the absolute term keeps
/// `D` anchored to the observation itself.
pub(crate) fn decoder_loss(
    tape: &mut Tape<'_>,
    decoded: &[Var],
    batch: &TrainingBatch,
    inc_scale: &[f32],
    absolute: f32,
) -> Result<Var> {
    let h = batch.horizon();
    if decoded.len() != h + 1 {
        return Err(input_err(
            "decoder loss",
            format!("{} decoded latents for horizon {h}", decoded.len()),
        ));
    }
    let od = batch.observations[0].cols();
    if decoded[0].shape() != batch.observations[0].shape() || inc_scale.len() != od {
        return Err(input_err(
            "batch.observations",
            format!(
                "decoder gives {:?}, data has {:?}",
                decoded[0].shape(),
                batch.observations[0].shape()
            ),
        ));
    }
    let mut sum = None;
    let o0 = &batch.observations[0];
    for k in 1..=h {
        let ok = &batch.observations[k];
        let inc: Vec<f32> = ok
            .data()
            .iter()
            .zip(o0.data())
            .map(|(a, b)| a - b)
            .collect();
        let target = tape.constant_from(o0.rows(), od, &inc)?;
        let inv: Vec<f32> = inc_scale.iter().map(|s| 1.0 / (k as f32 * s)).collect();
        let inv = tape.constant_from(1, od, &inv)?;
        let pred = tape.sub(decoded[k], decoded[0])?;
        let r = tape.sub(pred, target)?;
        let r = tape.mul(r, inv)?;
        let sq = tape.square(r)?;
        let l = tape.mean(sq)?;
        sum = acc(tape, sum, l, 1.0 / h as f32)?;
    }
    if absolute > 0.0 {
        for (k, &dk) in decoded.iter().enumerate() {
            let ot = tape.constant(&batch.observations[k]);
            let l = tape.mse(dk, ot)?;
            sum = acc(tape, sum, l, absolute / (h + 1) as f32)?;
        }
    }
    Ok(sum.expect("horizon ≥ 1"))
}

/// Reward, V and Q on `Ẑ_0..H−1` (ρ-weighted), observation anchor and decoder on `Ẑ_0..H`,
/// and the TD-MPC2 policy loss on the detached `Ẑ_0..H`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn head_losses(
    heads: &Heads,
    w: &crate::config::LossWeights,
    tape: &mut Tape<'_>,
    topo: &PackedTopology,
    batch: &TrainingBatch,
    p_act: Var,
    roll: &GraphRollout,
    y: &[Var],
    opts: &LossOptions,
    inc_scale: &[f32],
) -> Result<HeadLosses> {
    let ctx = HeadContext {
        heads,
        w,
        topo,
        batch,
        p_act,
        roll,
    };
    let td = ctx.td_losses(tape, y)?;
    let (observation, decode) = ctx.observation_losses(tape, inc_scale)?;
    let (policy, policy_q_t0) = ctx.policy_loss(tape, opts, &td.edge_embeddings)?;
    Ok(HeadLosses {
        reward: td.reward,
        value: td.value,
        q: td.q,
        observation,
        decode,
        policy,
        policy_q_t0,
    })
}

/// What every head loss reads: the heads, the weights, the batch and its topology, the
/// actuator embeddings `p_act` and the latent rollout.
struct HeadContext<'a> {
    heads: &'a Heads,
    w: &'a crate::config::LossWeights,
    topo: &'a PackedTopology,
    batch: &'a TrainingBatch,
    p_act: Var,
    roll: &'a GraphRollout,
}

/// The TD terms of the rollout and the edge embeddings `z_e` they computed.
struct TdLosses {
    reward: Option<Var>,
    value: Option<Var>,
    q: Option<Var>,
    edge_embeddings: Vec<Var>,
}

impl HeadContext<'_> {
    /// `L_r`, `L_V` and `L_Q` on `Ẑ_0..H−1` against the TD targets `y`, step `k` weighted by
    /// `ρ^k / H` (Q also by `1 / |ensemble|`).
    fn td_losses(&self, tape: &mut Tape<'_>, y: &[Var]) -> Result<TdLosses> {
        let (heads, topo, batch) = (self.heads, self.topo, self.batch);
        let h = batch.horizon();
        let (mut l_r, mut l_v, mut l_q) = (None, None, None);
        let mut rho = 1.0f32;
        let mut edge_embeddings = Vec::with_capacity(h);
        for (k, &yk) in y.iter().enumerate().take(h) {
            let (z, g) = (self.roll.latents[k], self.roll.readouts[k]);
            let a = tape.constant(&batch.actions[k]);
            let ze = heads
                .edge_embedding
                .forward(tape, topo, z, self.p_act, ParamMode::Train)?;
            edge_embeddings.push(ze);
            let r_hat = heads.reward.forward(tape, topo, g, z, ze, a)?;
            let rew = tape.constant(&batch.rewards[k]);
            let lr = tape.mse(r_hat, rew)?;
            l_r = acc(tape, l_r, lr, rho / h as f32)?;
            let v = heads.value.forward(tape, g, ParamMode::Train)?;
            let lv = tape.mse(v, yk)?;
            l_v = acc(tape, l_v, lv, rho / h as f32)?;
            for qh in &heads.q {
                let qv = qh.forward(tape, topo, g, ze, a, ParamMode::Train)?;
                let lq = tape.mse(qv, yk)?;
                l_q = acc(tape, l_q, lq, rho / (h * heads.q.len()) as f32)?;
            }
            rho *= self.w.rho;
        }
        Ok(TdLosses {
            reward: l_r,
            value: l_v,
            q: l_q,
            edge_embeddings,
        })
    }

    /// The observation anchor on `Ẑ_0..H` (weight `1 / (H + 1)` each) and the decoder loss.
    fn observation_losses(
        &self,
        tape: &mut Tape<'_>,
        inc_scale: &[f32],
    ) -> Result<(Option<Var>, Option<Var>)> {
        let (heads, batch) = (self.heads, self.batch);
        let h = batch.horizon();
        let mut l_obs = None;
        let mut decoded = Vec::with_capacity(h + 1);
        for (k, &zk) in self.roll.latents.iter().enumerate() {
            let xo = heads.observation.forward(tape, zk)?;
            let xt = tape.constant(&batch.node_features[k]);
            let lo = tape.mse(xo, xt)?;
            l_obs = acc(tape, l_obs, lo, 1.0 / (h + 1) as f32)?;
            decoded.push(heads.decoder.forward(tape, self.topo, zk)?);
        }
        let l_dec = decoder_loss(tape, &decoded, batch, inc_scale, self.w.decode_absolute)?;
        Ok((l_obs, Some(l_dec)))
    }

    /// The TD-MPC2 policy loss on the detached `Ẑ_0..H`, step `k` weighted by
    /// `ρ^k / (H + 1)`: `α · |A| · log π(a | z) − Q̄(z, a) / S` with Q through detached
    /// parameters. Returns it and the mean Q at `k = 0` (for the running scale `S`).
    fn policy_loss(
        &self,
        tape: &mut Tape<'_>,
        opts: &LossOptions,
        edge_embeddings: &[Var],
    ) -> Result<(Option<Var>, Vec<f32>)> {
        let (heads, topo, w) = (self.heads, self.topo, self.w);
        let h = self.batch.horizon();
        let mut l_pi = None;
        let mut policy_q_t0 = Vec::new();
        let mut rho = 1.0f32;
        let n_act = topo.actuators as f32;
        for (k, &zk) in self.roll.latents.iter().enumerate() {
            let zs = tape.stop_gradient(zk)?;
            let g = self.detached_readout(tape, k, zs)?;
            let p = heads.policy.forward(tape, topo, zs, self.p_act, g)?;
            let noise = policy_noise(opts, k, topo.graphs, topo.actuators);
            let eps = tape.constant_from(topo.actuator_rows(), 1, noise.data())?;
            let (a, _) = EdgePolicy::sample(tape, &p, eps)?;
            let logp = EdgePolicy::gaussian_log_density(tape, &p, eps)?;
            let logp = tape.segment_sum(logp, topo.actuator_graph)?;
            let ze = self.detached_edges(tape, k, zs, edge_embeddings)?;
            let mut q_sum = None;
            for qh in &heads.q {
                let qv = qh.forward(tape, topo, g, ze, a, ParamMode::Detached)?;
                q_sum = acc(tape, q_sum, qv, 1.0 / heads.q.len() as f32)?;
            }
            let q_avg = q_sum.ok_or_else(|| input_err("q_ensemble", "the ensemble is empty"))?;
            if k == 0 {
                policy_q_t0 = tape.value(q_avg).to_vec();
            }
            let ent = tape.scale(logp, w.entropy * n_act)?;
            let q_scaled = tape.scale(q_avg, 1.0 / opts.q_scale.max(1e-6))?;
            let per = tape.sub(ent, q_scaled)?;
            let lp = tape.mean(per)?;
            l_pi = acc(tape, l_pi, lp, rho / (h + 1) as f32)?;
            rho *= w.rho;
        }
        Ok((l_pi, policy_q_t0))
    }

    /// The readout `g` of the detached latent `zs` at step `k` through detached parameters.
    /// For `k < H` it has the value of the rollout's own readout: that is reused without its
    /// gradient path instead of being recomputed.
    fn detached_readout(&self, tape: &mut Tape<'_>, k: usize, zs: Var) -> Result<Var> {
        Ok(match self.roll.readouts.get(k) {
            Some(&g) => tape.stop_gradient(g)?,
            None => {
                self.heads
                    .readout
                    .forward_mode(tape, self.topo, zs, ParamMode::Detached)?
                    .g
            }
        })
    }

    /// The edge embeddings `z_e` of the detached latent `zs` at step `k` through detached
    /// parameters (for `k < H` the TD terms' own, without their gradient path).
    fn detached_edges(
        &self,
        tape: &mut Tape<'_>,
        k: usize,
        zs: Var,
        edge_embeddings: &[Var],
    ) -> Result<Var> {
        Ok(match edge_embeddings.get(k) {
            Some(&ze) => tape.stop_gradient(ze)?,
            None => self.heads.edge_embedding.forward(
                tape,
                self.topo,
                zs,
                self.p_act,
                ParamMode::Detached,
            )?,
        })
    }
}

/// Weighted sum of every present term and their values.
pub(crate) fn combine(
    tape: &mut Tape<'_>,
    w: &crate::config::LossWeights,
    l_dyn: Var,
    heads: HeadLosses,
    pair: (Option<Var>, f32),
    op: Option<Var>,
) -> Result<LossOutput> {
    let mut total = None;
    for (term, weight) in [
        (Some(l_dyn), w.dynamics),
        (heads.observation, w.observation),
        (heads.decode, w.decode),
        (heads.reward, w.reward),
        (heads.value, w.value),
        (heads.q, w.q),
        (pair.0, pair.1),
        (op, w.op),
        (heads.policy, w.policy),
    ] {
        if let Some(t) = term {
            total = acc(tape, total, t, weight)?;
        }
    }
    let total = total.expect("L_dyn is always present");
    let terms = LossTerms {
        total: tape.value(total)[0],
        dynamics: tape.value(l_dyn)[0],
        observation: value_of(tape, heads.observation),
        decode: value_of(tape, heads.decode),
        reward: value_of(tape, heads.reward),
        value: value_of(tape, heads.value),
        q: value_of(tape, heads.q),
        pair: value_of(tape, pair.0),
        op: value_of(tape, op),
        policy: value_of(tape, heads.policy),
        operator: OperatorDiagnostics::default(),
    };
    Ok(LossOutput {
        total,
        terms,
        policy_q_t0: heads.policy_q_t0,
    })
}

/// One step's `L_op` (Eq. operator_regularizer) before the `1 / H` weight:
/// `(λ_d ‖d‖² + λ_w ‖w‖² + λ_s ‖s‖₁) / G` over the batch's `G` graphs.
fn operator_penalty(
    tape: &mut Tape<'_>,
    op: &StructuredOperator,
    w: &crate::config::LossWeights,
    g: usize,
) -> Result<Var> {
    let d2 = tape.square(op.d)?;
    let d2 = tape.sum(d2)?;
    let w2 = tape.square(op.w)?;
    let w2 = tape.sum(w2)?;
    let s1 = tape.abs(op.s)?;
    let s1 = tape.sum(s1)?;
    let lo = tape.scale(d2, w.op_d / g as f32)?;
    let w2 = tape.scale(w2, w.op_w / g as f32)?;
    let lo = tape.add(lo, w2)?;
    let s1 = tape.scale(s1, w.op_s / g as f32)?;
    Ok(tape.add(lo, s1)?)
}

/// The latent rollout `Ẑ_0..H` of Eq. (total_loss) from the only encoding with gradient:
/// per step the transition, its rolled joint state, the operator penalty (mean over steps)
/// and the ρ-discounted `L_dyn` against the detached targets `z_tar`; the operator
/// diagnostics of the first step.
fn latent_rollout(
    model: &GraphOpWm,
    tape: &mut Tape<'_>,
    batch: &TrainingBatch,
    b: &Bound,
    z_tar: &[Var],
    leak: Option<&StaticInput>,
) -> Result<(GraphRollout, Var, Option<Var>, OperatorDiagnostics)> {
    let w = &model.config().loss;
    let (h, g) = (batch.horizon(), batch.graphs());
    let topo = b.topo;
    let mut z = encode_step(model, tape, &topo, batch, 0, ParamMode::Train)?;
    let js0 = tape.constant(&batch.joint_state[0]);
    let mut js = js0;
    let mut roll = GraphRollout {
        latents: vec![z],
        readouts: Vec::with_capacity(h),
    };
    let (mut l_dyn, mut l_op) = (None, None);
    let mut diagnostics = OperatorDiagnostics::default();
    let mut rho = 1.0f32;
    for (k, &zt) in z_tar.iter().enumerate() {
        let a = tape.constant(&batch.actions[k]);
        let ex = edge_features_with_actions(tape, &topo, js, a)?;
        let edges = DynamicEdges::new(topo, ex)?;
        let t = model.transition(tape, z, &edges, &b.factors, leak)?;
        js = model.rollout_joint_state(tape, &topo, t.z_next, js0)?;
        roll.readouts.push(t.readout.g);
        let op = &t.operator;
        let lo = operator_penalty(tape, op, w, g)?;
        l_op = acc(tape, l_op, lo, 1.0 / h as f32)?;
        if k == 0 {
            let vars = (z, t.z_next, zt, t.b_bar);
            diagnostics = OperatorDiagnostics::measure(tape, vars, op, &b.factors);
        }
        z = t.z_next;
        let ld = per_node_sq(tape, z, zt)?;
        l_dyn = acc(tape, l_dyn, ld, rho)?;
        roll.latents.push(z);
        rho *= w.rho;
    }
    Ok((roll, l_dyn.expect("horizon ≥ 1"), l_op, diagnostics))
}

/// Records Eq. (total_loss) for `batch` (and `pairs` if given) on a gradient tape.
pub fn total_loss(
    model: &GraphOpWm,
    tape: &mut Tape<'_>,
    batch: &TrainingBatch,
    pairs: Option<&TrainingPairs>,
    opts: &LossOptions,
) -> Result<LossOutput> {
    batch.validate("batch")?;
    let norm = &model.normalization;
    let (normalized, pairs, inc_scale) =
        graphop_tensor::profile::section("batch normalization", || {
            let normalized = norm.training_batch(model.params(), batch)?;
            let pairs = pairs
                .map(|p| norm.training_pairs(model.params(), p))
                .transpose()?;
            let inc_scale =
                norm.increment_scale(model.params(), normalized.observations[0].cols())?;
            Ok::<_, crate::error::WmError>((normalized, pairs, inc_scale))
        })?;
    let batch = &normalized;
    let cfg = model.config().clone();
    let w = &cfg.loss;
    let h = batch.horizon();
    let b = bind(model, tape, &batch.morphology)?;
    let topo = b.topo;
    let leak = cfg.ablation.leak_static_into_basis.then_some(&b.statics);

    // Targets without gradient and the TD targets, all H steps in one call each.
    let (topo_tar, z_tar_all, z_tar) = crate::flops::no_backward(|| {
        encode_stacked(model, tape, batch, 1, h, ParamMode::Detached)
    })?;
    let y = crate::flops::no_backward(|| {
        td_targets_stacked(&model.heads, w.gamma, tape, &topo_tar, batch, z_tar_all)
    })?;

    // The rollout Ẑ_0..H from the only encoding with gradient, L_dyn and L_op.
    let (roll, l_dyn, l_op, diagnostics) = latent_rollout(model, tape, batch, &b, &z_tar, leak)?;
    let heads = head_losses(
        &model.heads,
        w,
        tape,
        &topo,
        batch,
        b.p_act,
        &roll,
        &y,
        opts,
        &inc_scale,
    )?;
    let l_pair = match &pairs {
        Some(p) if cfg.pair_weight() > 0.0 => Some(pair_loss(model, tape, p)?),
        _ => None,
    };
    let mut out = combine(tape, w, l_dyn, heads, (l_pair, cfg.pair_weight()), l_op)?;
    out.terms.operator = diagnostics;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WmConfig;
    use crate::testutil::{training_batch, training_pairs as pairs, uniform};
    use graphop_tensor::{Adam, AdamConfig, Gradients, Module, Workspace};

    /// Overwrites every parameter with seeded uniform values (zero-initialized output layers
    /// would otherwise block the gradient of the layers below them on the first step).
    fn randomize(model: &mut GraphOpWm, seed: u64) {
        let ids = model.params().ids();
        for (k, id) in ids.into_iter().enumerate() {
            let (r, c) = model.params().get(id).shape();
            *model.params_mut().get_mut(id) = uniform(r, c, seed + k as u64);
        }
    }

    #[test]
    fn one_backward_of_the_total_loss_reaches_every_parameter() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 5).unwrap();
        randomize(&mut model, 1000);
        let batch = training_batch(&cfg, 3, 3, 1);
        let p = pairs(&cfg, 2, 3);
        let mut grads = Gradients::new(model.params());
        let mut ws = Workspace::new();
        let mut tape = Tape::new(model.params(), &mut ws);
        let out = total_loss(&model, &mut tape, &batch, Some(&p), &LossOptions::default()).unwrap();
        assert!(out.terms.total.is_finite());
        assert!(out.terms.pair > 0.0);
        tape.backward(out.total, &mut grads).unwrap();
        drop(tape);
        for id in model.trained_params() {
            let g = grads.get(id).data();
            assert!(
                g.iter().all(|v| v.is_finite()),
                "{}",
                model.params().name(id)
            );
            assert!(
                g.iter().any(|&v| v != 0.0),
                "no gradient reached `{}`",
                model.params().name(id)
            );
        }
        for id in model.heads.value_target.params() {
            assert!(
                grads.get(id).data().iter().all(|&v| v == 0.0),
                "the target V̄ must not be trained"
            );
        }
    }

    #[test]
    fn the_no_grad_loss_equals_the_recorded_loss_bit_for_bit() {
        // A recording tape runs every MLP layer by layer; a no-grad tape runs each as one
        // paneled `graphop_tensor::Mlp::forward_into` call (70 Hopper graphs: 280 node rows,
        // more than one 256-row panel). Both must give the same bits.
        for cfg in [WmConfig::tiny(), WmConfig::reference()] {
            let mut model = GraphOpWm::new(cfg.clone(), 5).unwrap();
            randomize(&mut model, 300);
            let batch = training_batch(&cfg, 70, 2, 4);
            let p = pairs(&cfg, 2, 2);
            let mut ws = Workspace::new();
            let mut tape = Tape::new(model.params(), &mut ws);
            let opts = LossOptions::default();
            let recorded = total_loss(&model, &mut tape, &batch, Some(&p), &opts).unwrap();
            drop(tape);
            let mut tape = Tape::no_grad(model.params(), &mut ws);
            let untaped = total_loss(&model, &mut tape, &batch, Some(&p), &opts).unwrap();
            assert!(recorded.terms.total.is_finite());
            assert_eq!(untaped.terms, recorded.terms);
        }
    }

    #[test]
    fn untrained_heads_predict_zero_so_the_reward_loss_is_the_mean_square_reward() {
        let cfg = WmConfig::tiny();
        let model = GraphOpWm::new(cfg.clone(), 5).unwrap();
        let batch = training_batch(&cfg, 4, 2, 3);
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(model.params(), &mut ws);
        let out = total_loss(&model, &mut tape, &batch, None, &LossOptions::default()).unwrap();
        let ms = |t: &Tensor| t.data().iter().map(|x| x * x).sum::<f32>() / t.len() as f32;
        let want = (ms(&batch.rewards[0]) + cfg.loss.rho * ms(&batch.rewards[1])) / 2.0;
        assert!(
            (out.terms.reward - want).abs() < 1e-6,
            "{} vs {want}",
            out.terms.reward
        );
        assert_eq!(out.terms.pair, 0.0);
    }

    #[test]
    fn pairs_that_do_not_start_at_the_aligned_pose_are_refused() {
        let cfg = WmConfig::tiny();
        let model = GraphOpWm::new(cfg.clone(), 5).unwrap();
        let batch = training_batch(&cfg, 2, 2, 1);
        let loss = |p: &TrainingPairs| {
            let mut ws = Workspace::new();
            let mut tape = Tape::new(model.params(), &mut ws);
            total_loss(&model, &mut tape, &batch, Some(p), &LossOptions::default())
                .map(|out| out.terms.pair)
        };
        let aligned = pairs(&cfg, 2, 2);
        assert!(loss(&aligned).unwrap() > 0.0);
        // The second side starting one step later (the old uniform start draw) is refused.
        let mut late = aligned.clone();
        late.second.joint_state[0] = late.second.joint_state[1].clone();
        let err = loss(&late).unwrap_err().to_string();
        assert!(err.contains("aligned pose"), "{err}");
        let mut other_actions = aligned.clone();
        other_actions.second.actions[0] = other_actions.second.actions[1].clone();
        assert!(loss(&other_actions).is_err());
    }

    #[test]
    fn pair_loss_uses_one_basis_for_both_operators() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 5).unwrap();
        randomize(&mut model, 77);
        let p = pairs(&cfg, 2, 1);
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(model.params(), &mut ws);
        let b1 = bind(&model, &mut tape, &p.first.morphology).unwrap();
        let b2 = bind(&model, &mut tape, &p.second.morphology).unwrap();
        let z1 = encode_step(
            &model,
            &mut tape,
            &b1.topo,
            &p.first,
            0,
            ParamMode::Detached,
        )
        .unwrap();
        let z2 = encode_step(
            &model,
            &mut tape,
            &b2.topo,
            &p.second,
            0,
            ParamMode::Detached,
        )
        .unwrap();
        let a = tape.constant(&p.first.actions[0]);
        let js1 = tape.constant(&p.first.joint_state[0]);
        let js2 = tape.constant(&p.second.joint_state[0]);
        let ex1 = edge_features_with_actions(&mut tape, &b1.topo, js1, a).unwrap();
        let ex2 = edge_features_with_actions(&mut tape, &b2.topo, js2, a).unwrap();
        let (b_bar, d1, d2, a1, a2) = paired_deltas(
            &model,
            &mut tape,
            (&b1.topo, &b1.factors, z1, ex1),
            (&b2.factors, z2, ex2),
            None,
        )
        .unwrap();
        // The shared basis is the first morphology's: recomputing it from z1 gives the same
        // bits; the second morphology's own basis differs.
        let e1 = DynamicEdges::new(b1.topo, ex1).unwrap();
        let e2 = DynamicEdges::new(b1.topo, ex2).unwrap();
        let own1 = model.basis_bar(&mut tape, z1, &e1, None).unwrap();
        let own2 = model.basis_bar(&mut tape, z2, &e2, None).unwrap();
        assert_eq!(tape.value(b_bar), tape.value(own1));
        assert_ne!(tape.value(b_bar), tape.value(own2));
        // Both predictions are their own operator applied to that one basis.
        let g = b1.topo.graphs;
        for (op, d) in [(a1, d1), (a2, d2)] {
            let dense = op.dense(&mut tape, &b1.topo).unwrap();
            let ab = tape.batched_matmul(dense, false, b_bar, false, g).unwrap();
            for (x, y) in tape.value(ab).iter().zip(tape.value(d)) {
                assert!((x - y).abs() < 1e-5);
            }
        }
        // Different operators give different predictions from the same basis.
        assert_ne!(tape.value(d1), tape.value(d2));
    }

    #[test]
    fn no_paired_loss_ablation_drops_the_term() {
        let mut cfg = WmConfig::tiny();
        cfg.ablation.no_paired_loss = true;
        let model = GraphOpWm::new(cfg.clone(), 5).unwrap();
        let batch = training_batch(&cfg, 2, 2, 3);
        let p = pairs(&cfg, 2, 2);
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(model.params(), &mut ws);
        let out = total_loss(&model, &mut tape, &batch, Some(&p), &LossOptions::default()).unwrap();
        assert_eq!(out.terms.pair, 0.0);
    }

    #[test]
    fn adam_steps_on_a_fixed_batch_lower_the_loss() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 9).unwrap();
        let batch = training_batch(&cfg, 8, 3, 4);
        let p = pairs(&cfg, 4, 3);
        let ids = model.trained_params();
        let mut opt = Adam::new(AdamConfig::adam(3e-3), model.params(), ids.clone()).unwrap();
        let mut grads = Gradients::new(model.params());
        let mut ws = Workspace::new();
        let mut first = None;
        let mut last = 0.0;
        for step in 0..60 {
            grads.zero();
            {
                let mut tape = Tape::new(model.params(), &mut ws);
                let opts = LossOptions {
                    q_scale: 1.0,
                    noise_seed: step,
                    first_segment: 0,
                };
                let out = total_loss(&model, &mut tape, &batch, Some(&p), &opts).unwrap();
                // The policy term is maximized against a moving Q; track the model terms.
                last = out.terms.total - cfg.loss.policy * out.terms.policy;
                first.get_or_insert(last);
                tape.backward(out.total, &mut grads).unwrap();
            }
            grads.clip_global_norm(&ids, 20.0);
            opt.step(model.params_mut(), &grads).unwrap();
            model.update_target(0.01).unwrap();
        }
        let first = first.unwrap();
        assert!(last < 0.7 * first, "loss {first} -> {last}");
    }
}
