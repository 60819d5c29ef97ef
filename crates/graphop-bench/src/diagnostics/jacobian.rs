//! The simulator's and the models' transition-Jacobian spectra.

use graphop_morph::MorphologyGraph;
use graphop_sim::{Env, LocomotionEnv};
use graphop_splits::{PreparedVariant, VariantDataset};
use graphop_tensor::Tensor;
use graphop_wm::{Latent, MorphologyBatch};

use super::differences::{differences, fd_checks};
use super::models::Loaded;
use super::setup::{State, action_tensor, env_of, observation_batch, repeat, states};
use super::spectrum::{BlockStructure, spectrum};
use super::{Ctx, MODEL_STEP, SIM_STEP, SIMULATOR, STATES, STEP_RATIO};
use crate::error::{Result, ResultExt as _, bail, ensure};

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

pub(super) fn simulator_spectrum(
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
        spectra.push(spectrum(fine.central.as_ref(), &blocks, rank)?);
    }
    ctx.push_spectrum(SIMULATOR, &spectra, &checks, rank);
    Ok(())
}

pub(super) fn model_spectrum(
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
        spectra.push(spectrum(fine.central.as_ref(), &blocks, rank)?);
    }
    if spectra.is_empty() {
        bail!("no states for the latent Jacobian");
    }
    let name = l.spec.name.clone();
    ctx.push_spectrum(&name, &spectra, &checks, rank);
    Ok(())
}
