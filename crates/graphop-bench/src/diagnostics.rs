//! The diagnostics of paper Sections 4.4 and 4.5, computed per family after training:
//!
//! - **Operator swap** (Sec. 4.4, "Operator-swap analysis"): one dynamic state, the operators
//!   of controlled morphology variants. For every state drawn from the base variant's dataset
//!   and its recorded action, each model predicts the next observation on the base variant
//!   and on each controlled variant (only the morphology input changes), anchored at the
//!   current observation as in the open-loop evaluation (`o_0 + D(z_1) − D(z_0)`); the
//!   simulator steps both variants from the same `qpos`, `qvel` under the same action. The model's induced
//!   change is compared with the simulator's: cosine similarity and relative magnitude, both
//!   in the observation space scaled by the training-split std. For GraphOp-WM the encoder and
//!   the basis take no static input, so `Z` and `B̄` are the same on every variant and the
//!   change is exactly `D(Z + A_k B̄) − D(Z + A_0 B̄)` (checked: the tokens must be
//!   bit-identical across variants). A caveat of holding `qpos` fixed: a longer leg at the
//!   base's joint angles puts the foot lower, so link-length swaps include contact
//!   penetration the simulator resolves in that step.
//! - **Transition-Jacobian spectrum** (Sec. 4.5, "retained only if numerical
//!   transition-Jacobian diagnostics show a rapidly decaying residual spectrum"): the
//!   simulator's one-step increment Jacobian `∂(x_{t+1} − x_t)/∂x_t` over `x = (qpos[1..],
//!   qvel)` by central finite differences, its coordinates grouped by the body their joint
//!   moves (graphop-morph's graph nodes; the root joints belong to the root). The local part
//!   (blocks of one body) and the graph-supported part (blocks of parent–child pairs) are
//!   removed; the singular values of the residual, divided by the increment Jacobian's
//!   Frobenius norm, are the spectrum. The same decomposition is applied to each graph
//!   model's latent increment Jacobian `∂(z_{t+1} − z_t)/∂z_t` through `WorldModel::next`
//!   (tokens grouped by body).
//!
//! Rule: diagnostics use each model's run on the `train` split with the profile's first seed.
//! The base variant is the training morphology nearest the canonical one (normalized space);
//! the controlled variants change one quantity of the base to each of four values: the
//! midpoint of the low extrapolation range, both ends of the training envelope and the
//! midpoint of the high extrapolation range (Table `tab:morphology_splits`). [`STATES`] states
//! of the base variant's dataset, spread over its segments and steps, serve both diagnostics.
//!
//! Rows (split [`DIAGNOSTIC_SPLIT`]) are cached under `out/diagnostics/<family>.csv` by a
//! content key of the runs and data they come from.

use std::path::{Path, PathBuf};

use crate::error::{BenchError, Result, ResultExt as _, bail, ensure, invalid};
use graphop_morph::MorphologyGraph;
use graphop_sim::{Env, EnvConfig, LocomotionEnv};
use graphop_splits::{
    Morphology, Multipliers, PreparedVariant, Quantity, Split, SplitTable, Variant, VariantDataset,
    sha256_hex,
};
use graphop_tensor::Tensor;
use graphop_wm::baselines::{GnnWm, MlpWm, MlpWmConfig};
use graphop_wm::trainer::Trainable;
use graphop_wm::{GraphOpWm, Latent, MorphologyBatch, ObservationBatch, WmConfig, WorldModel};

use super::csv::{self, Row};
use super::pipeline::{self, FamilyData};
use super::profile::{ModelKind, ModelSpec, Profile};

/// The `split` of every diagnostic row.
pub const DIAGNOSTIC_SPLIT: &str = "diagnostic";

/// The `model` of rows measured on the simulator alone.
pub const SIMULATOR: &str = "simulator";

/// States per family (both diagnostics).
pub const STATES: usize = 8;

/// Relative central-difference step of the simulator Jacobian: `h_i = STEP · max(1, |x_i|)`.
pub const SIM_STEP: f64 = 1e-6;

/// Relative central-difference step of a model's latent Jacobian (single precision).
pub const MODEL_STEP: f32 = 1e-3;

/// Each Jacobian is also taken with this many times the step; the relative change between the
/// two is reported as `spectrum:fd_step_change` (small: the differences are converged).
pub const STEP_RATIO: f64 = 10.0;

/// Version of the diagnostic definitions, part of the cache key.
const VERSION: &str = "graphop-diagnostics-v2";

/// The training split diagnostics are run on.
const TRAINING: Split = Split::Train;

// ---------------------------------------------------------------------------------------------
// Pure numerics: singular values, the Jacobian decomposition, change statistics.
// ---------------------------------------------------------------------------------------------

/// A dense row-major matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// `rows × cols` values, row-major.
    pub data: Vec<f64>,
}

impl Matrix {
    /// A zero matrix.
    pub fn zeros(rows: usize, cols: usize) -> Matrix {
        Matrix {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }

    /// Sets entry `(i, j)`.
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.data[i * self.cols + j] = v;
    }

    /// The Frobenius norm.
    pub fn frobenius(&self) -> f64 {
        self.data.iter().map(|v| v * v).sum::<f64>().sqrt()
    }
}

/// Singular values of `m` in decreasing order (one-sided Jacobi on the columns, to full
/// double precision; `min(rows, cols)` values).
pub fn singular_values(m: &Matrix) -> Vec<f64> {
    // Columns of the orientation with at most as many columns as rows, each contiguous.
    let cols: Vec<Vec<f64>> = if m.cols <= m.rows {
        (0..m.cols)
            .map(|j| (0..m.rows).map(|i| m.get(i, j)).collect())
            .collect()
    } else {
        (0..m.rows)
            .map(|i| m.data[i * m.cols..(i + 1) * m.cols].to_vec())
            .collect()
    };
    let mut a = cols;
    let n = a.len();
    for _sweep in 0..60 {
        let mut rotated = false;
        for p in 0..n {
            for q in p + 1..n {
                let (alpha, beta, gamma) = a[p]
                    .iter()
                    .zip(&a[q])
                    .fold((0.0, 0.0, 0.0), |(al, be, ga), (x, y)| {
                        (al + x * x, be + y * y, ga + x * y)
                    });
                if gamma == 0.0 || gamma.abs() <= 1e-15 * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = if zeta == 0.0 {
                    1.0
                } else {
                    zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt())
                };
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                let (left, right) = a.split_at_mut(q);
                for (x, y) in left[p].iter_mut().zip(right[0].iter_mut()) {
                    let (xv, yv) = (*x, *y);
                    *x = c * xv - s * yv;
                    *y = s * xv + c * yv;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let mut sv: Vec<f64> = a
        .iter()
        .map(|col| col.iter().map(|v| v * v).sum::<f64>().sqrt())
        .collect();
    sv.sort_by(|x, y| y.total_cmp(x));
    sv
}

/// Which body (graph node) each coordinate of a square Jacobian belongs to, and which bodies
/// are parent–child pairs of the kinematic tree.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockStructure {
    /// The node of each coordinate.
    pub node_of: Vec<usize>,
    /// Parent–child node pairs (joint edges).
    pub adjacent: Vec<(usize, usize)>,
}

impl BlockStructure {
    fn is_adjacent(&self, a: usize, b: usize) -> bool {
        self.adjacent
            .iter()
            .any(|&(p, c)| (p == a && c == b) || (p == b && c == a))
    }
}

/// A Jacobian split into its local, graph-supported and residual parts (they sum to it).
#[derive(Debug, Clone, PartialEq)]
pub struct Decomposition {
    /// Blocks within one node.
    pub local: Matrix,
    /// Blocks between parent–child pairs.
    pub graph: Matrix,
    /// Every other block.
    pub residual: Matrix,
}

/// Splits `j` (square, coordinates as in `blocks`) into local, graph-supported and residual
/// parts.
pub fn decompose(j: &Matrix, blocks: &BlockStructure) -> Result<Decomposition> {
    ensure!(
        j.rows == j.cols && j.rows == blocks.node_of.len(),
        "a {}x{} Jacobian for {} labelled coordinates",
        j.rows,
        j.cols,
        blocks.node_of.len()
    );
    let n = j.rows;
    let (mut local, mut graph, mut residual) = (
        Matrix::zeros(n, n),
        Matrix::zeros(n, n),
        Matrix::zeros(n, n),
    );
    for r in 0..n {
        for c in 0..n {
            let (a, b) = (blocks.node_of[r], blocks.node_of[c]);
            let target = if a == b {
                &mut local
            } else if blocks.is_adjacent(a, b) {
                &mut graph
            } else {
                &mut residual
            };
            target.set(r, c, j.get(r, c));
        }
    }
    Ok(Decomposition {
        local,
        graph,
        residual,
    })
}

/// The spectrum summary of one Jacobian.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Energy shares `‖part‖_F² / ‖J‖_F²` of the local, graph-supported and residual parts.
    pub shares: [f64; 3],
    /// Residual singular values divided by `‖J‖_F`, decreasing.
    pub normalized_sv: Vec<f64>,
    /// Fraction of the residual energy in its top `rank` singular values.
    pub top_rank_energy: f64,
}

/// The spectrum of `j` after removing its local and graph-supported parts.
pub fn spectrum(j: &Matrix, blocks: &BlockStructure, rank: usize) -> Result<Spectrum> {
    let d = decompose(j, blocks)?;
    let total = j.frobenius();
    ensure!(total > 0.0 && total.is_finite(), "Jacobian norm is {total}");
    let share = |m: &Matrix| (m.frobenius() / total).powi(2);
    let sv = singular_values(&d.residual);
    let energy: f64 = sv.iter().map(|s| s * s).sum();
    let top: f64 = sv.iter().take(rank).map(|s| s * s).sum();
    Ok(Spectrum {
        shares: [share(&d.local), share(&d.graph), share(&d.residual)],
        normalized_sv: sv.iter().map(|s| s / total).collect(),
        top_rank_energy: if energy > 0.0 { top / energy } else { 1.0 },
    })
}

/// Agreement of a model's induced changes with the simulator's over a set of states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangeAgreement {
    /// Cosine of the stacked change vectors (all states); `None` when either is zero.
    pub cosine: Option<f64>,
    /// Median over states of the per-state cosine; `None` when no state has both nonzero.
    pub median_cosine: Option<f64>,
    /// `‖Δ_model‖ / ‖Δ_sim‖` of the stacked vectors.
    pub magnitude_ratio: f64,
    /// RMS of the simulator's change per observation dimension.
    pub sim_rms: f64,
    /// RMS of the model's change per observation dimension.
    pub model_rms: f64,
}

/// Compares per-state change vectors (`model[s]`, `sim[s]` of equal lengths).
pub fn agreement(model: &[Vec<f64>], sim: &[Vec<f64>]) -> Result<ChangeAgreement> {
    ensure!(
        model.len() == sim.len() && !sim.is_empty(),
        "{} model and {} simulator change vectors",
        model.len(),
        sim.len()
    );
    let (mut dot, mut mm, mut ss, mut count) = (0.0, 0.0, 0.0, 0usize);
    let mut per_state = Vec::new();
    for (m, s) in model.iter().zip(sim) {
        ensure!(m.len() == s.len(), "change vectors of unequal length");
        let d: f64 = m.iter().zip(s).map(|(a, b)| a * b).sum();
        let nm: f64 = m.iter().map(|a| a * a).sum();
        let ns: f64 = s.iter().map(|a| a * a).sum();
        if nm > 0.0 && ns > 0.0 {
            per_state.push(d / (nm * ns).sqrt());
        }
        dot += d;
        mm += nm;
        ss += ns;
        count += s.len();
    }
    ensure!(ss > 0.0, "the simulator shows no change at any state");
    per_state.sort_by(f64::total_cmp);
    let median = match per_state.len() {
        0 => None,
        n if n % 2 == 1 => Some(per_state[n / 2]),
        n => Some(0.5 * (per_state[n / 2 - 1] + per_state[n / 2])),
    };
    #[allow(clippy::cast_precision_loss)] // a few hundred numbers
    let per_dim = count as f64;
    Ok(ChangeAgreement {
        cosine: (mm > 0.0).then(|| dot / (mm * ss).sqrt()),
        median_cosine: median,
        magnitude_ratio: (mm / ss).sqrt(),
        sim_rms: (ss / per_dim).sqrt(),
        model_rms: (mm / per_dim).sqrt(),
    })
}

/// Central, forward and backward difference Jacobians of `f` at `x` (columns per coordinate,
/// the increment form `∂(f(x) − x)/∂x` when `increment`), with steps `h_i = rel·max(1, |x_i|)`.
struct Differences {
    central: Matrix,
    forward: Matrix,
    backward: Matrix,
}

fn differences(
    x: &[f64],
    rel: f64,
    increment: bool,
    mut f: impl FnMut(&[Vec<f64>]) -> Result<Vec<Vec<f64>>>,
) -> Result<Differences> {
    let n = x.len();
    let mut points = vec![x.to_vec()];
    let steps: Vec<f64> = x.iter().map(|v| rel * v.abs().max(1.0)).collect();
    for i in 0..n {
        for sign in [1.0, -1.0] {
            let mut p = x.to_vec();
            p[i] += sign * steps[i];
            points.push(p);
        }
    }
    let values = f(&points)?;
    ensure!(
        values.len() == points.len(),
        "transition returned {} states for {} inputs",
        values.len(),
        points.len()
    );
    let m = values[0].len();
    ensure!(m == n, "transition maps {n} coordinates to {m}");
    let (mut central, mut forward, mut backward) = (
        Matrix::zeros(n, n),
        Matrix::zeros(n, n),
        Matrix::zeros(n, n),
    );
    for i in 0..n {
        let (plus, minus) = (&values[1 + 2 * i], &values[2 + 2 * i]);
        let id = |r: usize| if increment && r == i { 1.0 } else { 0.0 };
        for r in 0..n {
            central.set(r, i, (plus[r] - minus[r]) / (2.0 * steps[i]) - id(r));
            forward.set(r, i, (plus[r] - values[0][r]) / steps[i] - id(r));
            backward.set(r, i, (values[0][r] - minus[r]) / steps[i] - id(r));
        }
    }
    Ok(Differences {
        central,
        forward,
        backward,
    })
}

/// Sanity measures of a finite-difference Jacobian: the relative change when the step grows
/// by [`STEP_RATIO`], and the forward–backward asymmetry `‖J_f − J_b‖ / (2‖J_c‖)` (large at
/// kinks such as contact changes).
fn fd_checks(fine: &Differences, coarse: &Differences) -> (f64, f64) {
    let norm = fine.central.frobenius().max(f64::MIN_POSITIVE);
    let diff = |a: &Matrix, b: &Matrix| {
        a.data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    (
        diff(&fine.central, &coarse.central) / norm,
        diff(&fine.forward, &fine.backward) / (2.0 * norm),
    )
}

// ---------------------------------------------------------------------------------------------
// The benchmark side: variants, states, simulator, trained models, rows.
// ---------------------------------------------------------------------------------------------

/// The four values each controlled variant takes for its quantity.
pub fn controlled_values(table: &SplitTable, q: Quantity) -> [f64; 4] {
    let s = table.quantity(q);
    let mid = |lo: f64, hi: f64| 0.5 * (lo + hi);
    [
        mid(s.extrapolation_low.lo, s.extrapolation_low.hi),
        s.envelope.lo,
        s.envelope.hi,
        mid(s.extrapolation_high.lo, s.extrapolation_high.hi),
    ]
}

/// The base variant: the training morphology nearest the canonical one.
fn base_variant<'a>(table: &SplitTable, data: &'a FamilyData) -> Result<&'a Variant> {
    let canonical = Morphology::from_multipliers(Multipliers::CANONICAL)?;
    data.set
        .split(TRAINING)
        .map(|v| {
            (
                table.distance(&data.set.groups, &canonical, &v.morphology),
                v,
            )
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, v)| v)
        .with_context(|| format!("{}: no training variants", data.family))
}

/// The controlled variants of `base`: one quantity of the family (`quantities`, those that
/// apply to it) changed to each of its four values.
fn controlled_variants(
    table: &SplitTable,
    family: &str,
    quantities: &[Quantity],
    base: &Variant,
) -> Result<Vec<Variant>> {
    let mut out = Vec::new();
    for &q in quantities {
        for v in controlled_values(table, q) {
            let mut m = *base.morphology.multipliers();
            m.set(q, v);
            let morphology = Morphology::from_multipliers(m)?;
            out.push(Variant {
                id: morphology.id(family),
                split: base.split,
                morphology,
                nearest_train_distance: f64::NAN,
            });
        }
    }
    Ok(out)
}

/// The states of the diagnostics: `(segment, step)` spread over the dataset.
fn state_indices(d: &VariantDataset) -> Vec<(usize, usize)> {
    let (segs, steps) = (d.data.segments, d.data.steps);
    (0..STATES)
        .map(|j| (j % segs, (steps * (2 * j + 1)) / (2 * STATES)))
        .collect()
}

/// One state of the base dataset: simulator state, action and the model inputs.
struct State {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    action: Vec<f64>,
}

fn states(d: &VariantDataset) -> Vec<State> {
    let a = &d.data;
    state_indices(d)
        .into_iter()
        .map(|(seg, t)| {
            let r = seg * a.states() + t;
            let s = seg * a.steps + t;
            State {
                qpos: a.qpos[r * a.nq..(r + 1) * a.nq].to_vec(),
                qvel: a.qvel[r * a.nv..(r + 1) * a.nv].to_vec(),
                action: a.actions[s * a.action_dim..(s + 1) * a.action_dim].to_vec(),
            }
        })
        .collect()
}

/// The observation batch of the chosen states, as the dataset recorded them.
#[allow(clippy::cast_possible_truncation)] // the models compute in f32
fn observation_batch(d: &VariantDataset) -> Result<ObservationBatch> {
    let a = &d.data;
    let (n, e, od) = (a.n_nodes, a.n_edges, a.obs_dim);
    let nd = graphop_sim::NODE_FEATURE_DIM;
    let ed = graphop_sim::EDGE_FEATURE_DIM;
    let (mut nodes, mut joints, mut flat) = (Vec::new(), Vec::new(), Vec::new());
    let idx = state_indices(d);
    for &(seg, t) in &idx {
        let r = seg * a.states() + t;
        nodes.extend_from_slice(&a.node_features[r * n * nd..(r + 1) * n * nd]);
        for edge in a.edge_features[r * e * ed..(r + 1) * e * ed].chunks_exact(ed) {
            joints.extend_from_slice(&edge[..2]);
        }
        flat.extend(
            a.observations[r * od..(r + 1) * od]
                .iter()
                .map(|&v| v as f32),
        );
    }
    let g = idx.len();
    Ok(ObservationBatch {
        node_features: Tensor::from_vec(g * n, nd, nodes)?,
        joint_state: Tensor::from_vec(g * e, 2, joints)?,
        flat: Some(Tensor::from_vec(g, od, flat)?),
    })
}

#[allow(clippy::cast_possible_truncation)]
fn action_tensor(states: &[State]) -> Result<Tensor> {
    let a = states[0].action.len();
    let data: Vec<f32> = states
        .iter()
        .flat_map(|s| s.action.iter().map(|&v| v as f32))
        .collect();
    Ok(Tensor::from_vec(states.len(), a, data)?)
}

/// `t` stacked `k` times.
fn repeat(t: &Tensor, k: usize) -> Result<Tensor> {
    Ok(Tensor::from_vec(
        t.rows() * k,
        t.cols(),
        t.data().repeat(k),
    )?)
}

fn env_of(data: &FamilyData, p: &PreparedVariant) -> Result<LocomotionEnv> {
    let config = EnvConfig {
        terminate_when_unhealthy: false,
        reset_noise: false,
        max_episode_steps: None,
        features: false,
        // The observation the models decode (see `sim_next_observation`).
        contact_forces_in_observation: false,
    };
    LocomotionEnv::new(data.task, p.model.clone(), config)
        .with_context(|| format!("environment of variant {}", p.info.id))
}

/// The gymnasium observation after one step from `(qpos, qvel)` under `action`.
fn sim_next_observation(env: &mut LocomotionEnv, s: &State) -> Result<Vec<f64>> {
    env.reset_to_state(&s.qpos, &s.qvel)?;
    Ok(env.step(&s.action)?.observation.vector)
}

/// The state `(qpos[1..], qvel)` after one step from `x` (same layout) with root x `x0`.
fn sim_step_state(env: &mut LocomotionEnv, x0: f64, x: &[f64], action: &[f64]) -> Result<Vec<f64>> {
    let nq = env.model().nq();
    let mut qpos = Vec::with_capacity(nq);
    qpos.push(x0);
    qpos.extend_from_slice(&x[..nq - 1]);
    env.reset_to_state(&qpos, &x[nq - 1..])?;
    let step = env.step(action)?;
    ensure!(
        !step.diverged,
        "the simulator diverged during a finite difference"
    );
    let d = env.data();
    Ok(d.qpos()[1..].iter().chain(d.qvel()).copied().collect())
}

/// Coordinates of `(qpos[1..], qvel)` grouped by the body their joint moves (all seven
/// coordinates and six velocities of a free root belong to its body; a weld moves none).
fn sim_blocks(graph: &MorphologyGraph, model: &graphop_sim::Model) -> Result<BlockStructure> {
    let mut node_of_joint = vec![None; model.njnt()];
    let joints = graph
        .joint_edges
        .iter()
        .filter_map(|e| e.joint_id.map(|j| (j, e.child)))
        .chain(graph.root_joints.iter().map(|r| (r.joint_id, r.node)));
    for (joint, node) in joints {
        *node_of_joint
            .get_mut(joint)
            .with_context(|| format!("joint {joint} is not in the compiled model"))? = Some(node);
    }
    // Coordinate i belongs to the last joint whose first address is at most i.
    let owners = |adr: &[i32], len: usize, what: &str| -> Result<Vec<usize>> {
        (0..len)
            .map(|i| {
                adr.iter()
                    .rposition(|&a| usize::try_from(a).is_ok_and(|a| a <= i))
                    .and_then(|j| node_of_joint[j])
                    .with_context(|| format!("{what} {i} belongs to no graph joint"))
            })
            .collect()
    };
    let node_of_q = owners(model.jnt_qposadr(), model.nq(), "qpos")?;
    let node_of_v = owners(model.jnt_dofadr(), model.nv(), "qvel")?;
    let node_of = node_of_q[1..].iter().chain(&node_of_v).copied().collect();
    Ok(BlockStructure {
        node_of,
        adjacent: adjacency(graph),
    })
}

fn adjacency(graph: &MorphologyGraph) -> Vec<(usize, usize)> {
    graph
        .joint_edges
        .iter()
        // An edge from the world joins no two bodies.
        .filter_map(|e| e.parent.map(|p| (p, e.child)))
        .collect()
}

/// A trained model loaded from its run directory.
struct Loaded {
    spec: ModelSpec,
    model: Box<dyn WorldModel>,
}

fn run_key(dir: &Path) -> Result<String> {
    let path = dir.join("key.txt");
    Ok(std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?
        .trim()
        .to_string())
}

/// Loads the finished checkpoint of a run: the model configuration from the checkpoint's
/// metadata, the parameters from its safetensors file.
fn load_model(spec: &ModelSpec, dir: &Path, steps: u64) -> Result<Box<dyn WorldModel>> {
    let latest = dir.join("latest");
    let name = std::fs::read_to_string(&latest)
        .with_context(|| format!("cannot read {}", latest.display()))?;
    let params = dir.join(name.trim()).join("params.safetensors");
    let (_, meta) = graphop_tensor::io::load_tensors(&params)
        .with_context(|| format!("reading {}", params.display()))?;
    let field = |k: &str| {
        meta.get(k)
            .ok_or_else(|| invalid!("{}: metadata `{k}` is missing", params.display()))
    };
    let step: u64 = field("step")?.parse().context("metadata `step`")?;
    ensure!(
        step >= steps,
        "{}: checkpoint at step {step}, the profile trains {steps}",
        params.display()
    );
    let config = field("model_config")?;
    fn with_params<M: Trainable + WorldModel + 'static>(
        mut m: M,
        params: &Path,
    ) -> Result<Box<dyn WorldModel>> {
        Trainable::params_mut(&mut m)
            .load(params)
            .with_context(|| format!("loading {}", params.display()))?;
        Ok(Box::new(m))
    }
    let bad = |e: serde_json::Error| BenchError::Context {
        context: format!("{}: metadata `model_config`", params.display()),
        source: Box::new(e.into()),
    };
    match spec.kind {
        ModelKind::Graphop => {
            let cfg: WmConfig = serde_json::from_str(config).map_err(bad)?;
            with_params(GraphOpWm::new(cfg, 0)?, &params)
        }
        ModelKind::Gnn => {
            let cfg: WmConfig = serde_json::from_str(config).map_err(bad)?;
            with_params(GnnWm::new(cfg, 0)?, &params)
        }
        ModelKind::Mlp | ModelKind::MlpContext => {
            let cfg: MlpWmConfig = serde_json::from_str(config).map_err(bad)?;
            with_params(MlpWm::new(cfg, 0)?, &params)
        }
    }
}

/// Whether a model kind sees the morphology (the flat MLP does not: its swap is zero).
fn sees_morphology(kind: ModelKind) -> bool {
    kind != ModelKind::Mlp
}

/// The rank r whose top-r residual energy is reported: the first graphop model's rank.
fn report_rank(profile: &Profile) -> usize {
    profile
        .models
        .iter()
        .find(|m| m.kind == ModelKind::Graphop)
        .and_then(|m| m.rank)
        .unwrap_or_else(|| WmConfig::reference().rank)
}

struct Ctx<'a> {
    data: &'a FamilyData,
    base: &'a Variant,
    seed: u64,
    rows: Vec<Row>,
}

impl Ctx<'_> {
    fn push(&mut self, variant: &str, model: &str, metric: &str, horizon: usize, value: f64) {
        self.rows.push(Row {
            family: self.data.family.clone(),
            split: DIAGNOSTIC_SPLIT.into(),
            variant: variant.into(),
            model: model.into(),
            seed: self.seed,
            metric: metric.into(),
            horizon,
            value,
        });
    }

    fn push_spectrum(
        &mut self,
        model: &str,
        spectra: &[Spectrum],
        checks: &[(f64, f64)],
        rank: usize,
    ) {
        let base = self.base.id.clone();
        #[allow(clippy::cast_precision_loss)]
        let n = spectra.len() as f64;
        let mean = |f: &dyn Fn(&Spectrum) -> f64| spectra.iter().map(f).sum::<f64>() / n;
        for (i, name) in ["local_share", "graph_share", "residual_share"]
            .iter()
            .enumerate()
        {
            let v = mean(&|s| s.shares[i]);
            self.push(&base, model, &format!("spectrum:{name}"), 0, v);
        }
        let v = mean(&|s| s.top_rank_energy);
        self.push(&base, model, "spectrum:topr_energy", rank, v);
        let len = spectra[0].normalized_sv.len();
        for k in 0..len {
            let vals: Vec<f64> = spectra.iter().map(|s| s.normalized_sv[k]).collect();
            let mean = vals.iter().sum::<f64>() / n;
            let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = vals.iter().copied().fold(0.0, f64::max);
            self.push(&base, model, "spectrum:sv", k + 1, mean);
            self.push(&base, model, "spectrum:sv_min", k + 1, lo);
            self.push(&base, model, "spectrum:sv_max", k + 1, hi);
        }
        let worst = |f: fn(&(f64, f64)) -> f64| checks.iter().map(f).fold(0.0, f64::max);
        self.push(&base, model, "spectrum:fd_step_change", 0, worst(|c| c.0));
        self.push(&base, model, "spectrum:fd_asymmetry", 0, worst(|c| c.1));
        self.push(&base, model, "spectrum:states", 0, n);
    }
}

/// What both kinds of diagnostic rows share: the variants, states and scales of a family.
struct Setup<'a> {
    data: &'a FamilyData,
    base: Variant,
    base_data: &'a VariantDataset,
    controlled: Vec<Variant>,
    /// The base, then the controlled variants.
    prepared: Vec<PreparedVariant>,
    states: Vec<State>,
    std: Vec<f64>,
    rank: usize,
    /// Content key of all of the above.
    key: String,
}

impl<'a> Setup<'a> {
    fn new(profile: &Profile, data: &'a FamilyData) -> Result<Setup<'a>> {
        let table = &data.table;
        let base = base_variant(table, data)?.clone();
        let base_data = data
            .datasets
            .variants
            .iter()
            .find(|d| d.info().id == base.id)
            .with_context(|| format!("{}: no dataset of base variant {}", data.family, base.id))?;
        let quantities = data
            .set
            .groups
            .quantities()
            .map_err(|e| invalid!("families.{}.quantities: {e}", data.family))?;
        let controlled = controlled_variants(table, &data.family, &quantities, &base)?;
        let fm = &data.family_model;
        let prepared: Vec<PreparedVariant> = std::iter::once(&base)
            .chain(&controlled)
            .map(|v| PreparedVariant::new(fm, v).with_context(|| format!("variant {}", v.id)))
            .collect::<Result<_>>()?;
        let std = data
            .normalizers
            .iter()
            .find(|n| n.split == TRAINING)
            .with_context(|| format!("no {TRAINING} normalizers for {}", data.family))?
            .observation
            .scales();
        let rank = report_rank(profile);
        let mut key = format!(
            "{VERSION}\n{STATES} {SIM_STEP:?} {MODEL_STEP:?} {STEP_RATIO:?} {rank}\n{}\n{std:?}\n",
            base_data.meta.cache_key
        );
        for p in &prepared {
            key.push_str(&p.info.mjcf_sha256);
            key.push('\n');
        }
        Ok(Setup {
            data,
            states: states(base_data),
            base,
            base_data,
            controlled,
            prepared,
            std,
            rank,
            key,
        })
    }

    fn ctx(&self, seed: u64) -> Ctx<'_> {
        Ctx {
            data: self.data,
            base: &self.base,
            seed,
            rows: Vec::new(),
        }
    }

    /// The simulator's std-scaled change of the next observation, controlled variant `k`
    /// minus the base, per state.
    fn sim_changes(&self) -> Result<Vec<Vec<Vec<f64>>>> {
        let mut next: Vec<Vec<Vec<f64>>> = Vec::with_capacity(self.prepared.len());
        for p in &self.prepared {
            let mut env = env_of(self.data, p)?;
            next.push(
                self.states
                    .iter()
                    .map(|s| sim_next_observation(&mut env, s))
                    .collect::<Result<_>>()?,
            );
        }
        Ok(next[1..]
            .iter()
            .map(|k| {
                k.iter()
                    .zip(&next[0])
                    .map(|(a, b)| scaled_change(a, b, &self.std))
                    .collect()
            })
            .collect())
    }
}

fn scaled_change(a: &[f64], b: &[f64], std: &[f64]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .zip(std)
        .map(|((x, y), s)| (x - y) / s)
        .collect()
}

fn cache_path(out: &Path, family: &str, name: &str) -> PathBuf {
    out.join("diagnostics")
        .join(family)
        .join(format!("{name}.csv"))
}

fn store(path: &Path, key: &str, rows: &[Row]) -> Result<()> {
    crate::pipeline::write_rows(path, key, rows)
}

/// The family's morphology and simulator rows: the `multiplier:*` / `override:*` rows of every
/// variant of the split set and of the diagnostic variants, the simulator's operator-swap
/// change sizes and its transition-Jacobian spectrum (cached under
/// `out/diagnostics/<family>/simulator.csv`).
pub fn family_rows(profile: &Profile, data: &FamilyData, out: &Path) -> Result<Vec<Row>> {
    let mut rows = csv::multiplier_rows(&data.family, &data.set.variants, None);
    let setup = Setup::new(profile, data)?;
    let path = cache_path(out, &data.family, SIMULATOR);
    let key = sha256_hex(&setup.key);
    if let Some(cached) = cached(&path, &key) {
        tracing::info!(family = %data.family, "simulator diagnostics reused");
        rows.extend(cached);
        return Ok(rows);
    }
    let mut ctx = setup.ctx(profile.seeds[0]);
    ctx.rows = csv::multiplier_rows(
        &data.family,
        std::iter::once(&setup.base).chain(&setup.controlled),
        Some(DIAGNOSTIC_SPLIT),
    );
    let sim = setup.sim_changes()?;
    for (k, v) in setup.controlled.iter().enumerate() {
        let zero: Vec<Vec<f64>> = sim[k].iter().map(|c| vec![0.0; c.len()]).collect();
        let a = agreement(&zero, &sim[k])?;
        ctx.push(&v.id, SIMULATOR, "opswap:sim_change", 1, a.sim_rms);
    }
    simulator_spectrum(&mut ctx, &setup.prepared[0], &setup.states, setup.rank)?;
    store(&path, &key, &ctx.rows)?;
    rows.extend(ctx.rows);
    Ok(rows)
}

/// A model's diagnostic rows (operator swap for models that see the morphology, latent
/// spectrum for graph models) from its run on `train`; empty unless `seed` is the profile's
/// first seed. Cached under `out/diagnostics/<family>/<model>.csv`.
pub fn model_rows(
    profile: &Profile,
    data: &FamilyData,
    spec: &ModelSpec,
    seed: u64,
    out: &Path,
) -> Result<Vec<Row>> {
    if seed != profile.seeds[0]
        || !(sees_morphology(spec.kind) || matches!(spec.kind, ModelKind::Graphop | ModelKind::Gnn))
    {
        return Ok(Vec::new());
    }
    let dir = pipeline::run_dir(out, &data.family, TRAINING, &spec.name, seed);
    let run =
        run_key(&dir).with_context(|| format!("{}: diagnostics of {}", data.family, spec.name))?;
    let setup = Setup::new(profile, data)?;
    let path = cache_path(out, &data.family, &spec.name);
    let key = sha256_hex(&format!("{}{run}\n", setup.key));
    if let Some(cached) = cached(&path, &key) {
        tracing::info!(family = %data.family, model = %spec.name, "model diagnostics reused");
        return Ok(cached);
    }
    let mut loaded = Loaded {
        spec: spec.clone(),
        model: load_model(spec, &dir, profile.train.steps)
            .with_context(|| format!("{}: model {}", data.family, spec.name))?,
    };
    let mut ctx = setup.ctx(seed);
    if sees_morphology(spec.kind) {
        operator_swap(&mut ctx, &setup, &mut loaded)?;
    }
    if matches!(spec.kind, ModelKind::Graphop | ModelKind::Gnn) {
        let graph = MorphologyGraph::from_mjcf_str(&setup.prepared[0].mjcf)
            .with_context(|| format!("graph of {}", setup.base.id))?;
        let r = spec.rank.unwrap_or(setup.rank);
        model_spectrum(
            &mut ctx,
            &mut loaded,
            &setup.prepared[0],
            &graph,
            setup.base_data,
            r,
        )?;
    }
    store(&path, &key, &ctx.rows)?;
    Ok(ctx.rows)
}

fn cached(path: &Path, key: &str) -> Option<Vec<Row>> {
    crate::pipeline::cached_rows(path, key).ok().flatten()
}

fn operator_swap(ctx: &mut Ctx<'_>, setup: &Setup<'_>, l: &mut Loaded) -> Result<()> {
    let sim_change = setup.sim_changes()?;
    let obs = observation_batch(setup.base_data)?;
    let actions = action_tensor(&setup.states)?;
    let g = setup.states.len();
    let mut predictions: Vec<Vec<Vec<f64>>> = Vec::with_capacity(setup.prepared.len());
    let mut tokens0: Option<Tensor> = None;
    for p in &setup.prepared {
        let graphs = vec![&p.statics; g];
        let mb = MorphologyBatch::from_static_graphs(&graphs)?;
        let mctx = l.model.prepare(&mb)?;
        let z = l.model.encode(&mctx, &obs)?;
        if l.spec.kind == ModelKind::Graphop {
            match &tokens0 {
                None => tokens0 = Some(z.tokens.clone()),
                Some(t0) => ensure!(
                    t0.data() == z.tokens.data(),
                    "{}: GraphOp-WM tokens depend on the morphology (information separation broken)",
                    l.spec.name
                ),
            }
        }
        // The benchmark's prediction of the next observation, anchored at the current one
        // (`o_0 + D(z_1) − D(z_0)`, as the open-loop evaluation); `o_0` is shared by every
        // variant and cancels in the change, so `D(z_1) − D(z_0)` is kept.
        let next = l.model.next(&mctx, &z, &actions)?;
        let d1 = l.model.decode(&mctx, &next)?;
        let d0 = l.model.decode(&mctx, &z)?;
        let od = d1.cols();
        predictions.push(
            d1.data()
                .chunks_exact(od)
                .zip(d0.data().chunks_exact(od))
                .map(|(a, b)| {
                    a.iter()
                        .zip(b)
                        .map(|(x, y)| f64::from(*x) - f64::from(*y))
                        .collect()
                })
                .collect(),
        );
    }
    let name = l.spec.name.clone();
    for (k, v) in setup.controlled.iter().enumerate() {
        let model_change: Vec<Vec<f64>> = predictions[k + 1]
            .iter()
            .zip(&predictions[0])
            .map(|(a, b)| scaled_change(a, b, &setup.std))
            .collect();
        let a = agreement(&model_change, &sim_change[k])
            .with_context(|| format!("operator swap on variant {}", v.id))?;
        if let Some(c) = a.cosine {
            ctx.push(&v.id, &name, "opswap:cosine", 1, c);
        }
        if let Some(c) = a.median_cosine {
            ctx.push(&v.id, &name, "opswap:cosine_median", 1, c);
        }
        ctx.push(&v.id, &name, "opswap:magnitude_ratio", 1, a.magnitude_ratio);
        ctx.push(&v.id, &name, "opswap:model_change", 1, a.model_rms);
    }
    Ok(())
}

fn simulator_spectrum(
    ctx: &mut Ctx<'_>,
    base: &PreparedVariant,
    states: &[State],
    rank: usize,
) -> Result<()> {
    let graph = MorphologyGraph::from_mjcf_str(&base.mjcf)
        .with_context(|| format!("graph of {}", base.info.id))?;
    let blocks = sim_blocks(&graph, &base.model)?;
    let mut env = env_of(ctx.data, base)?;
    let (mut spectra, mut checks) = (Vec::new(), Vec::new());
    for s in states {
        let x: Vec<f64> = s.qpos[1..].iter().chain(&s.qvel).copied().collect();
        let mut f = |points: &[Vec<f64>]| -> Result<Vec<Vec<f64>>> {
            points
                .iter()
                .map(|p| sim_step_state(&mut env, s.qpos[0], p, &s.action))
                .collect()
        };
        let fine = differences(&x, SIM_STEP, true, &mut f)?;
        let coarse = differences(&x, SIM_STEP * STEP_RATIO, true, &mut f)?;
        checks.push(fd_checks(&fine, &coarse));
        spectra.push(spectrum(&fine.central, &blocks, rank)?);
    }
    ctx.push_spectrum(SIMULATOR, &spectra, &checks, rank);
    Ok(())
}

fn model_spectrum(
    ctx: &mut Ctx<'_>,
    l: &mut Loaded,
    base: &PreparedVariant,
    graph: &MorphologyGraph,
    base_data: &VariantDataset,
    rank: usize,
) -> Result<()> {
    let obs = observation_batch(base_data)?;
    let g = STATES.min(obs.flat.as_ref().map_or(0, Tensor::rows));
    let graphs = vec![&base.statics; g];
    let mctx = l
        .model
        .prepare(&MorphologyBatch::from_static_graphs(&graphs)?)?;
    let z = l.model.encode(&mctx, &obs)?;
    let n_nodes = graph.nodes.len();
    if z.tokens.rows() != g * n_nodes {
        return Ok(()); // Not a per-body latent.
    }
    let d = z.tokens.cols();
    let per = n_nodes * d;
    let edges = z.joint_state.rows() / g;
    let actions = action_tensor(&states(base_data))?;
    let blocks = BlockStructure {
        node_of: (0..per).map(|i| i / d).collect(),
        adjacent: adjacency(graph),
    };
    let (mut spectra, mut checks) = (Vec::new(), Vec::new());
    let one = MorphologyBatch::from_static_graphs(&[&base.statics])?;
    let one_ctx = l.model.prepare(&one)?;
    for s in 0..g {
        let x: Vec<f64> = z.tokens.data()[s * per..(s + 1) * per]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let js = Tensor::from_slice(
            edges,
            2,
            &z.joint_state.data()[s * edges * 2..(s + 1) * edges * 2],
        )?;
        let act = Tensor::from_slice(
            1,
            actions.cols(),
            &actions.data()[s * actions.cols()..(s + 1) * actions.cols()],
        )?;
        let model = &mut l.model;
        let mut f = |points: &[Vec<f64>]| -> Result<Vec<Vec<f64>>> {
            let k = points.len();
            #[allow(clippy::cast_possible_truncation)]
            let tokens: Vec<f32> = points.iter().flatten().map(|&v| v as f32).collect();
            let latent = Latent {
                graphs: k,
                tokens: Tensor::from_vec(k * n_nodes, d, tokens)?,
                joint_state: repeat(&js, k)?,
            };
            let next = model.next(&one_ctx.repeat(k), &latent, &repeat(&act, k)?)?;
            Ok(next
                .tokens
                .data()
                .chunks_exact(per)
                .map(|r| r.iter().map(|&v| f64::from(v)).collect())
                .collect())
        };
        let fine = differences(&x, f64::from(MODEL_STEP), true, &mut f)?;
        let coarse = differences(&x, f64::from(MODEL_STEP) * STEP_RATIO, true, &mut f)?;
        checks.push(fd_checks(&fine, &coarse));
        spectra.push(spectrum(&fine.central, &blocks, rank)?);
    }
    if spectra.is_empty() {
        bail!("no states for the latent Jacobian");
    }
    let name = l.spec.name.clone();
    ctx.push_spectrum(&name, &spectra, &checks, rank);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> Matrix {
        let mut m = Matrix::zeros(rows, cols);
        for i in 0..rows {
            for j in 0..cols {
                m.set(i, j, f(i, j));
            }
        }
        m
    }

    #[test]
    fn singular_values_of_known_matrices() {
        // diag(3, 2, 1) rotated on both sides keeps its singular values.
        let (c, s) = (0.6_f64, 0.8_f64);
        let rot = matrix(3, 3, |i, j| match (i, j) {
            (0, 0) | (1, 1) => c,
            (0, 1) => -s,
            (1, 0) => s,
            (2, 2) => 1.0,
            _ => 0.0,
        });
        let diag = [3.0, 2.0, 1.0];
        let m = matrix(3, 3, |i, j| {
            (0..3)
                .map(|k| rot.get(i, k) * diag[k] * rot.get(j, k))
                .sum()
        });
        let sv = singular_values(&m);
        for (a, b) in sv.iter().zip(diag) {
            assert!((a - b).abs() < 1e-12, "{sv:?}");
        }
        // A rank-one 2x4 outer product u v^T has one singular value |u| |v|.
        let sv = singular_values(&matrix(2, 4, |i, j| (i + 1) as f64 * (j as f64 - 1.5)));
        let expected = 5f64.sqrt() * 5f64.sqrt();
        assert_eq!(sv.len(), 2);
        assert!(
            (sv[0] - expected).abs() < 1e-12 && sv[1].abs() < 1e-12,
            "{sv:?}"
        );
    }

    /// A chain 0 - 1 - 2 - 3 with two coordinates per node.
    fn chain() -> BlockStructure {
        BlockStructure {
            node_of: vec![0, 0, 1, 1, 2, 2, 3, 3],
            adjacent: vec![(0, 1), (1, 2), (2, 3)],
        }
    }

    #[test]
    fn decomposition_recovers_local_graph_and_low_rank_parts() {
        let b = chain();
        let n = b.node_of.len();
        // Local: block-diagonal; graph: parent-child blocks; low rank: u u^T restricted to
        // the non-adjacent blocks (nodes two or more apart).
        let local = matrix(n, n, |i, j| {
            if b.node_of[i] == b.node_of[j] {
                1.0 + (i * n + j) as f64 * 0.1
            } else {
                0.0
            }
        });
        let graph = matrix(n, n, |i, j| {
            let (a, c) = (b.node_of[i], b.node_of[j]);
            if a.abs_diff(c) == 1 {
                0.5 - 0.01 * (i + j) as f64
            } else {
                0.0
            }
        });
        let u: Vec<f64> = (0..n).map(|i| (i as f64 + 1.0).sqrt()).collect();
        let low = matrix(n, n, |i, j| {
            if b.node_of[i].abs_diff(b.node_of[j]) >= 2 {
                0.3 * u[i] * u[j]
            } else {
                0.0
            }
        });
        let j = matrix(n, n, |r, c| {
            local.get(r, c) + graph.get(r, c) + low.get(r, c)
        });
        let d = decompose(&j, &b).unwrap();
        assert_eq!(d.local, local);
        assert_eq!(d.graph, graph);
        assert_eq!(d.residual, low);
        let s = spectrum(&j, &b, 2).unwrap();
        let total = j.frobenius().powi(2);
        assert!((s.shares.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((s.shares[2] - low.frobenius().powi(2) / total).abs() < 1e-12);
        // The residual (a masked rank-one matrix) has its singular values matching an
        // independent computation and sums of squares equal to its energy.
        let sv_energy: f64 = s.normalized_sv.iter().map(|v| v * v).sum();
        assert!((sv_energy - s.shares[2]).abs() < 1e-10);
        assert!(s.top_rank_energy > 0.0 && s.top_rank_energy <= 1.0);
        // A residual that is exactly rank one puts all its energy in the top value.
        let mut rank_one = Matrix::zeros(n, n);
        for (r, c) in [(0, 4), (0, 6), (1, 4), (1, 6)] {
            rank_one.set(r, c, (r + 1) as f64 * (c as f64 - 3.0));
        }
        let j2 = matrix(n, n, |r, c| local.get(r, c) + rank_one.get(r, c));
        let s2 = spectrum(&j2, &b, 1).unwrap();
        assert!((s2.top_rank_energy - 1.0).abs() < 1e-12, "{s2:?}");
        assert!(s2.normalized_sv[1] < 1e-12);
        assert!(decompose(&Matrix::zeros(3, 3), &b).is_err());
    }

    #[test]
    fn central_differences_of_a_known_map() {
        // f(x) = x + (x0 x1, sin x1): increment Jacobian [[x1, x0], [0, cos x1]].
        let x = [0.7, -1.3];
        let f = |p: &[Vec<f64>]| -> Result<Vec<Vec<f64>>> {
            Ok(p.iter()
                .map(|v| vec![v[0] + v[0] * v[1], v[1] + v[1].sin()])
                .collect())
        };
        let fine = differences(&x, 1e-6, true, f).unwrap();
        let coarse = differences(&x, 1e-5, true, f).unwrap();
        let want = [[x[1], x[0]], [0.0, x[1].cos()]];
        for (r, row) in want.iter().enumerate() {
            for (c, w) in row.iter().enumerate() {
                assert!((fine.central.get(r, c) - w).abs() < 1e-8);
            }
        }
        let (step, asym) = fd_checks(&fine, &coarse);
        assert!(step < 1e-6 && asym < 1e-5, "{step} {asym}");
        // A kink (|x|) shows up as forward-backward asymmetry.
        let kink = |p: &[Vec<f64>]| -> Result<Vec<Vec<f64>>> {
            Ok(p.iter().map(|v| vec![v[0].abs(), v[1]]).collect())
        };
        let k = differences(&[0.0, 1.0], 1e-6, false, kink).unwrap();
        let (_, asym) = fd_checks(&k, &k);
        assert!(asym > 0.4, "{asym}");
    }

    #[test]
    fn agreement_of_known_changes() {
        let sim = vec![vec![1.0, 0.0], vec![0.0, 2.0]];
        let same = agreement(&sim, &sim).unwrap();
        assert!((same.cosine.unwrap() - 1.0).abs() < 1e-12);
        assert!((same.magnitude_ratio - 1.0).abs() < 1e-12);
        let flipped: Vec<Vec<f64>> = sim
            .iter()
            .map(|v| v.iter().map(|x| -0.5 * x).collect())
            .collect();
        let a = agreement(&flipped, &sim).unwrap();
        assert!((a.cosine.unwrap() + 1.0).abs() < 1e-12);
        assert!((a.magnitude_ratio - 0.5).abs() < 1e-12);
        assert_eq!(a.median_cosine, Some(-1.0));
        let zero = vec![vec![0.0, 0.0]; 2];
        let z = agreement(&zero, &sim).unwrap();
        assert_eq!(
            (z.cosine, z.median_cosine, z.magnitude_ratio),
            (None, None, 0.0)
        );
        assert!(agreement(&sim, &zero).is_err());
        assert!(agreement(&sim[..1], &sim).is_err());
    }

    #[test]
    fn controlled_values_lie_on_both_sides_of_the_envelope() {
        let table = SplitTable::from_path(crate::test_root().join("data/splits.toml")).unwrap();
        for q in Quantity::ALL {
            let v = controlled_values(&table, q);
            let env = table.quantity(q).envelope;
            assert!(v[0] < env.lo && v[1] == env.lo && v[2] == env.hi && v[3] > env.hi);
        }
    }
}
