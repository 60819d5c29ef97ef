//! What every diagnostic row of a family shares: the base and controlled variants, the
//! states drawn from the base dataset, the training-split scales and the simulator.

use graphop_sim::{Env, EnvConfig, LocomotionEnv};
use graphop_splits::{
    Morphology, Multipliers, PreparedVariant, Quantity, SplitTable, Variant, VariantDataset,
};
use graphop_tensor::Tensor;
use graphop_wm::ObservationBatch;

use super::models::report_rank;
use super::swap::scaled_change;
use super::{Ctx, MODEL_STEP, SIM_STEP, STATES, STEP_RATIO, TRAINING, VERSION};
use crate::error::{Result, ResultExt as _, invalid};
use crate::pipeline::FamilyData;
use crate::profile::Profile;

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
pub(super) fn state_indices(d: &VariantDataset) -> Vec<(usize, usize)> {
    let (segs, steps) = (d.data.segments, d.data.steps);
    (0..STATES)
        .map(|j| (j % segs, (steps * (2 * j + 1)) / (2 * STATES)))
        .collect()
}

/// One state of the base dataset: simulator state, action and the model inputs.
pub(super) struct State {
    pub(super) qpos: Vec<f64>,
    pub(super) qvel: Vec<f64>,
    pub(super) action: Vec<f64>,
}

pub(super) fn states(d: &VariantDataset) -> Vec<State> {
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
pub(super) fn observation_batch(d: &VariantDataset) -> Result<ObservationBatch> {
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
pub(super) fn action_tensor(states: &[State]) -> Result<Tensor> {
    let a = states[0].action.len();
    let data: Vec<f32> = states
        .iter()
        .flat_map(|s| s.action.iter().map(|&v| v as f32))
        .collect();
    Ok(Tensor::from_vec(states.len(), a, data)?)
}

/// `t` stacked `k` times.
pub(super) fn repeat(t: &Tensor, k: usize) -> Result<Tensor> {
    Ok(Tensor::from_vec(
        t.rows() * k,
        t.cols(),
        t.data().repeat(k),
    )?)
}

pub(super) fn env_of(data: &FamilyData, p: &PreparedVariant) -> Result<LocomotionEnv> {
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

/// What both kinds of diagnostic rows share: the variants, states and scales of a family.
pub(super) struct Setup<'a> {
    pub(super) data: &'a FamilyData,
    pub(super) base: Variant,
    pub(super) base_data: &'a VariantDataset,
    pub(super) controlled: Vec<Variant>,
    /// The base, then the controlled variants.
    pub(super) prepared: Vec<PreparedVariant>,
    pub(super) states: Vec<State>,
    pub(super) std: Vec<f64>,
    pub(super) rank: usize,
    /// Content key of all of the above.
    pub(super) key: String,
}

impl<'a> Setup<'a> {
    pub(super) fn new(profile: &Profile, data: &'a FamilyData) -> Result<Setup<'a>> {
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

    pub(super) fn ctx(&self, seed: u64) -> Ctx<'_> {
        Ctx {
            data: self.data,
            base: &self.base,
            seed,
            rows: Vec::new(),
        }
    }

    /// The simulator's std-scaled change of the next observation, controlled variant `k`
    /// minus the base, per state.
    pub(super) fn sim_changes(&self) -> Result<Vec<Vec<Vec<f64>>>> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
