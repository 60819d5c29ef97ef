//! Datasets of the benchmark: fixed-length segments collected per variant through
//! graphop-sim with a mix of exploration policies (health termination off, the healthy flag
//! recorded), paired segments between random pairs of training variants (same normalized
//! initial pose, same action sequence), stored as safetensors with a JSON metadata header and
//! a checksum, and cached by the content hash of (MJCF text, collection config, seed).
//!
//! File layout (`<dir>/<variant id>.safetensors`, pairs `<dir>/pair_<id a>_<id b>.safetensors`):
//! per side (no prefix for a variant file, `a/` and `b/` for a pair) the arrays
//! `node_features` f32 `[S, L+1, N, 14]`, `edge_features` f32 `[S, L+1, E, 3]` (q, q̇,
//! control), `actions` f64 `[S, L, A]` (normalized), `rewards` f64 `[S, L]`, `healthy` u8
//! `[S, L+1]`, `qpos` f64 `[S, L+1, nq]`, `qvel` f64 `[S, L+1, nv]`, `observations` f64
//! `[S, L+1, obs]` (gymnasium), and the static graph `static/node_attrs` f32 `[N, 21]`,
//! `static/edge_attrs` f32 `[E, 16]`, `static/edges` i64 `[E, 2]` (parent, child),
//! `static/actuator_edges` i64 `[A]`, `static/node_type` i64 `[N]`, `static/root_and_types`
//! i64 `[2]` and, for a graph with welds only (Ant), `static/welds` i64 `[W]` (the weld
//! edges, ascending); shared `seeds` u64 `[S]` and `policy` u64 `[S]` (index into the
//! policy mix). The observation is gymnasium's without Ant's contact forces
//! ([`DatasetMeta::observation_omits`]).
//! The safetensors metadata holds `graphop.metadata` ([`DatasetMeta`] as JSON) and
//! `graphop.checksum`: the SHA-256 of the metadata text and of every tensor (name, dtype,
//! shape, bytes, in name order). A file whose checksum, parse or metadata does not match is
//! never used: it is regenerated.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use graphop_morph::{
    EDGE_STATIC_DIM, EDGE_STATIC_NAMES, MorphologyGraph, NODE_STATIC_DIM, NODE_STATIC_NAMES,
    StaticGraph, Topology,
};
use graphop_sim::{
    EDGE_FEATURE_DIM, EDGE_FEATURE_NAMES, EnvConfig, Model, NODE_FEATURE_DIM, NODE_FEATURE_NAMES,
    NoiseSpec, PairedJob, RolloutJob, Task, Trajectory,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::SplitsError;
use crate::family_model::FamilyModel;
use crate::fsio::write_atomic_with;
use crate::manifest::sha256_hex;
use crate::morphology::Override;
use crate::quantity::Multipliers;
use crate::variant::{Split, Variant};

/// The format tag of dataset files; part of every cache key.
pub const FORMAT: &str = "graphop-dataset-v2";

/// Segment collections stop retrying a segment whose simulation diverged after this many
/// seeds.
pub const MAX_ATTEMPTS: u64 = 16;

/// One exploration policy of the collection mix.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ExplorationPolicy {
    /// Independent uniform actions in `[-1, 1)`.
    Uniform,
    /// Temporally correlated Ornstein–Uhlenbeck noise of stationary std `sigma` and lag-one
    /// correlation `rho`, clipped to `[-1, 1]`.
    OrnsteinUhlenbeck {
        /// Lag-one autocorrelation in `[0, 1)`.
        rho: f64,
        /// Stationary standard deviation.
        sigma: f64,
    },
    /// The behaviour policy that locomotes: random-shooting MPC through the variant's own
    /// simulator (graphop-sim's `planner`), `samples` candidates of `horizon` steps,
    /// perturbation std `sigma`, exploration noise std `action_sigma` on the executed action.
    /// Paired segments replay the first variant's planned actions on the second.
    Planner {
        /// Candidate sequences per step.
        samples: usize,
        /// Steps each candidate is simulated.
        horizon: usize,
        /// Std of the candidates' perturbations.
        sigma: f64,
        /// Std of the exploration noise on the executed action.
        action_sigma: f64,
    },
}

impl ExplorationPolicy {
    /// The graphop-sim noise (or planner) of this policy.
    pub fn noise(self) -> NoiseSpec {
        match self {
            ExplorationPolicy::Uniform => NoiseSpec::Uniform,
            ExplorationPolicy::OrnsteinUhlenbeck { rho, sigma } => {
                NoiseSpec::OrnsteinUhlenbeck { rho, sigma }
            }
            ExplorationPolicy::Planner {
                samples,
                horizon,
                sigma,
                action_sigma,
            } => NoiseSpec::Planner(graphop_sim::PlannerSpec {
                samples,
                horizon,
                sigma,
                action_sigma,
            }),
        }
    }
}

/// How datasets are collected (sizes come from the benchmark profile).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectionConfig {
    /// Segments per variant.
    pub segments_per_variant: usize,
    /// Steps (transitions) per segment; each segment has `segment_length + 1` states.
    pub segment_length: usize,
    /// The policy mix: segment `i` uses `policies[i % policies.len()]` (repeat an entry to
    /// weight it).
    pub policies: Vec<ExplorationPolicy>,
    /// Pairs of training variants (per training split) that get paired segments, drawn
    /// without repeats: every distinct pair when absent, none at 0.
    #[serde(default)]
    pub paired_pairs: Option<usize>,
    /// Paired segments per pair. Each starts at a state of the first variant's own segments
    /// and at its aligned counterpart on the second (the paper's aligned pose).
    pub paired_segments_per_pair: usize,
    /// Steps of each paired segment (the transitions from the aligned start that the paired
    /// loss uses).
    #[serde(default = "default_paired_segment_length")]
    pub paired_segment_length: usize,
    /// Seed of every random choice of the collection.
    pub seed: u64,
}

fn default_paired_segment_length() -> usize {
    1
}

impl CollectionConfig {
    /// A config with the default policy mix: uniform, and OU noise (ρ = 0.9) at σ = 0.25,
    /// 0.5 and 1.0.
    pub fn new(
        segments_per_variant: usize,
        segment_length: usize,
        paired_pairs: usize,
        paired_segments_per_pair: usize,
        seed: u64,
    ) -> CollectionConfig {
        let ou = |sigma| ExplorationPolicy::OrnsteinUhlenbeck { rho: 0.9, sigma };
        CollectionConfig {
            segments_per_variant,
            segment_length,
            policies: vec![ExplorationPolicy::Uniform, ou(0.25), ou(0.5), ou(1.0)],
            paired_pairs: Some(paired_pairs),
            paired_segments_per_pair,
            paired_segment_length: default_paired_segment_length(),
            seed,
        }
    }

    /// Parses a TOML config and validates it.
    pub fn from_toml(text: &str, origin: &str) -> Result<CollectionConfig, SplitsError> {
        let config: CollectionConfig =
            toml::from_str(text).map_err(|e| SplitsError::CollectionConfig {
                field: "(file)",
                message: format!("{origin}: {e}"),
            })?;
        config.validate()?;
        Ok(config)
    }

    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), SplitsError> {
        let fail = |field, message: &str| {
            Err(SplitsError::CollectionConfig {
                field,
                message: message.to_string(),
            })
        };
        if self.segments_per_variant == 0 {
            return fail("segments_per_variant", "must be at least 1");
        }
        if self.segment_length == 0 {
            return fail("segment_length", "must be at least 1");
        }
        if self.policies.is_empty() {
            return fail("policies", "must list at least one policy");
        }
        for p in &self.policies {
            if let Err(e) = p.noise().validate() {
                return fail("policies", &e.to_string());
            }
        }
        if self.paired_pairs != Some(0) && self.paired_segments_per_pair == 0 {
            return fail(
                "paired_segments_per_pair",
                "must be at least 1 when pairs are asked",
            );
        }
        if self.paired_segment_length == 0 || self.paired_segment_length > self.segment_length {
            return fail(
                "paired_segment_length",
                "must be at least 1 and at most segment_length",
            );
        }
        Ok(())
    }

    /// The environment of every collected segment: gymnasium's without termination or a
    /// time limit, and without Ant's contact forces in the observation (the models decode
    /// root and joint coordinates only).
    fn env_config() -> EnvConfig {
        EnvConfig {
            terminate_when_unhealthy: false,
            reset_noise: true,
            max_episode_steps: None,
            features: true,
            contact_forces_in_observation: false,
        }
    }
}

/// The identity of one variant inside a dataset's metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantInfo {
    /// The variant id.
    pub id: String,
    /// Its split.
    pub split: Split,
    /// Its multipliers.
    pub multipliers: Multipliers,
    /// Its overrides.
    pub overrides: Vec<Override>,
    /// SHA-256 of its MJCF text.
    pub mjcf_sha256: String,
}

/// The JSON metadata header of a dataset file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetMeta {
    /// [`crate::DATASET_FORMAT`].
    pub format: String,
    /// The family.
    pub family: String,
    /// One variant (a variant file) or two (a pair file: same starts and actions).
    pub variants: Vec<VariantInfo>,
    /// The collection config (its `seed` is the collection seed).
    pub collection: CollectionConfig,
    /// The cache key: SHA-256 of the format, the MJCF texts and the collection config.
    pub cache_key: String,
    /// Column names of `node_features`.
    pub node_features: Vec<String>,
    /// Column names of `edge_features`.
    pub edge_features: Vec<String>,
    /// Column names of `static/node_attrs`.
    pub node_static: Vec<String>,
    /// Column names of `static/edge_attrs`.
    pub edge_static: Vec<String>,
    /// The MuJoCo version the data were simulated with (`mj_version`, e.g. 222).
    pub mujoco_version: i32,
    /// What the recorded observation leaves out of gymnasium's default one, if anything:
    /// `cfrc_ext` for Ant (its clipped contact forces, see
    /// [`graphop_sim::EnvConfig::contact_forces_in_observation`]); absent for the other
    /// tasks, whose observation is gymnasium's (so their files are unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observation_omits: Option<String>,
}

/// The arrays of S fixed-length segments of one variant, row-major as in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentArrays {
    /// Segments S.
    pub segments: usize,
    /// Steps per segment L.
    pub steps: usize,
    /// Body nodes N.
    pub n_nodes: usize,
    /// Joint edges E.
    pub n_edges: usize,
    /// Actuators A.
    pub action_dim: usize,
    /// gymnasium observation width.
    pub obs_dim: usize,
    /// Generalized coordinates.
    pub nq: usize,
    /// Degrees of freedom.
    pub nv: usize,
    /// `[S, L+1, N, 14]`.
    pub node_features: Vec<f32>,
    /// `[S, L+1, E, 3]`.
    pub edge_features: Vec<f32>,
    /// `[S, L, A]`.
    pub actions: Vec<f64>,
    /// `[S, L]`.
    pub rewards: Vec<f64>,
    /// `[S, L+1]`.
    pub healthy: Vec<bool>,
    /// `[S, L+1, nq]`.
    pub qpos: Vec<f64>,
    /// `[S, L+1, nv]`.
    pub qvel: Vec<f64>,
    /// `[S, L+1, obs]`.
    pub observations: Vec<f64>,
    /// The variant's static graph.
    pub statics: StaticGraph,
}

/// The dataset of one variant.
#[derive(Debug, Clone, PartialEq)]
pub struct VariantDataset {
    /// The metadata header.
    pub meta: DatasetMeta,
    /// The seed of each segment (reset noise and policy).
    pub seeds: Vec<u64>,
    /// The policy (index into the mix) of each segment.
    pub policy: Vec<u64>,
    /// The segments.
    pub data: SegmentArrays,
}

/// Paired segments of two variants: segment `i` of both sides starts at one state at the
/// aligned pose (state `origin_step[i]` of the first variant's own segment
/// `origin_segment[i]`, and its counterpart on the second) and replays that segment's
/// actions.
#[derive(Debug, Clone, PartialEq)]
pub struct PairDataset {
    /// The metadata header (two variants).
    pub meta: DatasetMeta,
    /// The seed each segment's start was drawn with.
    pub seeds: Vec<u64>,
    /// The policy of the first variant's segment each start was taken from.
    pub policy: Vec<u64>,
    /// The first variant's segment each start was taken from.
    pub origin_segment: Vec<u64>,
    /// The step of that segment the start is.
    pub origin_step: Vec<u64>,
    /// First variant's segments.
    pub first: SegmentArrays,
    /// Second variant's segments.
    pub second: SegmentArrays,
}

/// Whether a dataset came from the cache.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CacheStatus {
    /// A valid file with matching metadata was reused.
    Reused,
    /// No file existed; the data were collected.
    Collected,
    /// A file existed but was unusable (the reason); the data were collected again.
    Regenerated(String),
}

fn seed_from(parts: &[&[u8]]) -> u64 {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    let d = h.finalize();
    u64::from_le_bytes(d[..8].try_into().expect("8 bytes"))
}

fn cache_key(texts: &[&str], config: &CollectionConfig) -> String {
    let mut h = Sha256::new();
    h.update(FORMAT.as_bytes());
    for t in texts {
        h.update((t.len() as u64).to_le_bytes());
        h.update(t.as_bytes());
    }
    let json = serde_json::to_string(config).expect("a config always serializes");
    h.update(json.as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// A variant ready for collection: its MJCF, compiled model and static graph.
#[derive(Debug, Clone)]
pub struct PreparedVariant {
    /// The variant's identity.
    pub info: VariantInfo,
    /// Its MJCF text.
    pub mjcf: String,
    /// The compiled model.
    pub model: Arc<Model>,
    /// Its static graph.
    pub statics: StaticGraph,
}

impl PreparedVariant {
    /// Writes the variant's MJCF, compiles it and builds its graph, checking that the graph's
    /// nodes and edges are the simulator's feature rows in the same order.
    pub fn new(fm: &FamilyModel, variant: &Variant) -> Result<PreparedVariant, SplitsError> {
        let edited = fm.variant(&variant.morphology)?;
        let mjcf = edited.to_mjcf_string();
        let id = variant.id.clone();
        let model = Arc::new(
            Model::from_xml_str(&mjcf).map_err(|source| SplitsError::Sim {
                id: id.clone(),
                source,
            })?,
        );
        let graph = MorphologyGraph::from_mjcf(&edited).map_err(|e| SplitsError::VariantGraph {
            id: id.clone(),
            message: e.to_string(),
        })?;
        let layout =
            graphop_sim::FeatureLayout::new(&model).map_err(|source| SplitsError::Sim {
                id: id.clone(),
                source,
            })?;
        let mismatch = |message: String| SplitsError::VariantGraph {
            id: id.clone(),
            message,
        };
        if graph.nodes.len() != layout.n_nodes() || graph.joint_edges.len() != layout.n_edges() {
            return Err(mismatch(format!(
                "graph has {} nodes and {} edges, the simulator {} and {}",
                graph.nodes.len(),
                graph.joint_edges.len(),
                layout.n_nodes(),
                layout.n_edges()
            )));
        }
        for (i, node) in graph.nodes.iter().enumerate() {
            if model.body_name(i + 1) != Some(node.name.as_str()) {
                return Err(mismatch(format!(
                    "node {i} `{}` is not body {}",
                    node.name,
                    i + 1
                )));
            }
        }
        for (e, (g, s)) in graph.joint_edges.iter().zip(layout.edges()).enumerate() {
            if g.name != s.name || g.child + 1 != s.child_body {
                return Err(mismatch(format!(
                    "edge {e} `{}` is not the simulator's edge `{}`",
                    g.name, s.name
                )));
            }
        }
        let statics = StaticGraph::of(&graph).map_err(|e| mismatch(e.to_string()))?;
        Ok(PreparedVariant {
            info: VariantInfo {
                id,
                split: variant.split,
                multipliers: *variant.morphology.multipliers(),
                overrides: variant.morphology.overrides().to_vec(),
                mjcf_sha256: sha256_hex(&mjcf),
            },
            mjcf,
            model,
            statics,
        })
    }
}

fn meta(
    task: Task,
    family: &str,
    sides: &[&PreparedVariant],
    config: &CollectionConfig,
) -> DatasetMeta {
    let texts: Vec<&str> = sides.iter().map(|p| p.mjcf.as_str()).collect();
    let names = |n: &[&str]| n.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    DatasetMeta {
        format: FORMAT.to_string(),
        family: family.to_string(),
        variants: sides.iter().map(|p| p.info.clone()).collect(),
        collection: config.clone(),
        cache_key: cache_key(&texts, config),
        node_features: names(&NODE_FEATURE_NAMES),
        edge_features: names(&EDGE_FEATURE_NAMES),
        node_static: names(&NODE_STATIC_NAMES),
        edge_static: names(&EDGE_STATIC_NAMES),
        mujoco_version: graphop_sim::bound_version(),
        observation_omits: (task.spec().contact_cost)
            .filter(|c| {
                c.in_observation && !CollectionConfig::env_config().contact_forces_in_observation
            })
            .map(|_| "cfrc_ext".to_string()),
    }
}

// The simulator's feature rows are what graphop-morph's dynamic batches carry. The recorded
// column names are the simulator's (they describe how the values were computed).
const _: () = assert!(NODE_FEATURE_DIM == graphop_morph::NODE_DYNAMIC_DIM);
const _: () = assert!(EDGE_FEATURE_DIM == graphop_morph::EDGE_DYNAMIC_DIM);

impl SegmentArrays {
    fn from_trajectories(trajs: &[Trajectory], statics: StaticGraph) -> SegmentArrays {
        let t0 = &trajs[0];
        let mut s = SegmentArrays {
            segments: trajs.len(),
            steps: t0.len(),
            n_nodes: t0.n_nodes,
            n_edges: t0.n_edges,
            action_dim: t0.action_dim,
            obs_dim: t0.obs_dim,
            nq: t0.nq,
            nv: t0.nv,
            node_features: Vec::new(),
            edge_features: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            healthy: Vec::new(),
            qpos: Vec::new(),
            qvel: Vec::new(),
            observations: Vec::new(),
            statics,
        };
        // The model computes in single precision; the exact state is kept in qpos/qvel.
        #[allow(clippy::cast_possible_truncation)]
        for t in trajs {
            s.node_features.extend(t.nodes.iter().map(|&v| v as f32));
            s.edge_features.extend(t.edges.iter().map(|&v| v as f32));
            s.actions.extend_from_slice(&t.actions);
            s.rewards.extend_from_slice(&t.rewards);
            s.healthy.extend_from_slice(&t.healthy);
            s.qpos.extend_from_slice(&t.qpos);
            s.qvel.extend_from_slice(&t.qvel);
            s.observations.extend_from_slice(&t.observations);
        }
        s
    }

    /// Number of states per segment, L + 1.
    pub fn states(&self) -> usize {
        self.steps + 1
    }
}

fn segment_seed(config: &CollectionConfig, shas: &[&str], segment: usize, attempt: u64) -> u64 {
    let mut parts: Vec<&[u8]> = vec![b"segment"];
    let seed = config.seed.to_le_bytes();
    let seg = (segment as u64).to_le_bytes();
    let att = attempt.to_le_bytes();
    parts.push(&seed);
    for s in shas {
        parts.push(s.as_bytes());
    }
    parts.push(&seg);
    parts.push(&att);
    seed_from(&parts)
}

/// Collects the segments of one variant (in parallel on the current rayon pool; the result
/// does not depend on the number of threads).
pub fn collect_variant(
    task: Task,
    family: &str,
    variant: &PreparedVariant,
    config: &CollectionConfig,
) -> Result<VariantDataset, SplitsError> {
    config.validate()?;
    let sha = variant.info.mjcf_sha256.as_str();
    let results: Vec<Result<(u64, Trajectory), SplitsError>> = (0..config.segments_per_variant)
        .into_par_iter()
        .map(|i| {
            let policy = config.policies[i % config.policies.len()];
            for attempt in 0..MAX_ATTEMPTS {
                let job = RolloutJob {
                    task,
                    model: variant.model.clone(),
                    config: CollectionConfig::env_config(),
                    seed: segment_seed(config, &[sha], i, attempt),
                    noise: policy.noise(),
                    steps: config.segment_length,
                };
                let t = job.run().map_err(|source| SplitsError::Sim {
                    id: variant.info.id.clone(),
                    source,
                })?;
                if !t.diverged && t.len() == config.segment_length {
                    return Ok((job.seed, t));
                }
            }
            Err(SplitsError::Diverged {
                id: variant.info.id.clone(),
                segment: i,
                attempts: MAX_ATTEMPTS,
            })
        })
        .collect();
    let mut seeds = Vec::with_capacity(results.len());
    let mut trajs = Vec::with_capacity(results.len());
    for r in results {
        let (s, t) = r?;
        seeds.push(s);
        trajs.push(t);
    }
    Ok(VariantDataset {
        meta: meta(task, family, &[variant], config),
        seeds,
        policy: (0..config.segments_per_variant)
            .map(|i| (i % config.policies.len()) as u64)
            .collect(),
        data: SegmentArrays::from_trajectories(&trajs, variant.statics.clone()),
    })
}

/// Collects the paired segments of two variants: segment `i` starts at a state of `a`'s own
/// dataset `a_data` drawn from the collection seed (segment and step uniform), and at its
/// aligned counterpart on `b`; both replay `a`'s next `paired_segment_length` actions.
pub fn collect_pair(
    task: Task,
    family: &str,
    (a, a_data): (&PreparedVariant, &VariantDataset),
    b: &PreparedVariant,
    config: &CollectionConfig,
) -> Result<PairDataset, SplitsError> {
    config.validate()?;
    let shas = [a.info.mjcf_sha256.as_str(), b.info.mjcf_sha256.as_str()];
    let pair_id = format!("{}_{}", a.info.id, b.info.id);
    let results: Vec<Result<(PairOrigin, Trajectory, Trajectory), SplitsError>> =
        (0..config.paired_segments_per_pair)
            .into_par_iter()
            .map(|i| {
                for attempt in 0..MAX_ATTEMPTS {
                    let origin = PairOrigin::draw(segment_seed(config, &shas, i, attempt), a_data);
                    let (ta, tb) = origin.job(task, a, b, a_data).run().map_err(|source| {
                        SplitsError::Sim {
                            id: pair_id.clone(),
                            source,
                        }
                    })?;
                    let full =
                        |t: &Trajectory| !t.diverged && t.len() == config.paired_segment_length;
                    if full(&ta) && full(&tb) {
                        return Ok((origin, ta, tb));
                    }
                }
                Err(SplitsError::Diverged {
                    id: pair_id.clone(),
                    segment: i,
                    attempts: MAX_ATTEMPTS,
                })
            })
            .collect();
    let mut origins = Vec::new();
    let (mut ta, mut tb) = (Vec::new(), Vec::new());
    for r in results {
        let (o, x, y) = r?;
        origins.push(o);
        ta.push(x);
        tb.push(y);
    }
    Ok(PairDataset {
        meta: meta(task, family, &[a, b], config),
        seeds: origins.iter().map(|o| o.seed).collect(),
        policy: origins.iter().map(|o| a_data.policy[o.segment]).collect(),
        origin_segment: origins.iter().map(|o| o.segment as u64).collect(),
        origin_step: origins.iter().map(|o| o.step as u64).collect(),
        first: SegmentArrays::from_trajectories(&ta, a.statics.clone()),
        second: SegmentArrays::from_trajectories(&tb, b.statics.clone()),
    })
}

/// Where a paired segment starts: state `step` of the first variant's segment `segment`.
#[derive(Clone, Copy, Debug)]
struct PairOrigin {
    seed: u64,
    segment: usize,
    step: usize,
}

impl PairOrigin {
    /// A start drawn from `seed`: a segment of `a_data`, then a step that leaves
    /// `paired_segment_length` recorded actions.
    fn draw(seed: u64, a_data: &VariantDataset) -> PairOrigin {
        let length = a_data.meta.collection.paired_segment_length;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let segment = rng.random_range(0..a_data.data.segments);
        let step = rng.random_range(0..=a_data.data.steps - length);
        PairOrigin {
            seed,
            segment,
            step,
        }
    }

    /// The graphop-sim job of this start.
    fn job(
        &self,
        task: Task,
        a: &PreparedVariant,
        b: &PreparedVariant,
        a_data: &VariantDataset,
    ) -> PairedJob {
        let d = &a_data.data;
        let length = a_data.meta.collection.paired_segment_length;
        let state = self.segment * d.states() + self.step;
        let act = (self.segment * d.steps + self.step) * d.action_dim;
        PairedJob {
            task,
            a: a.model.clone(),
            b: b.model.clone(),
            config: CollectionConfig::env_config(),
            seed: self.seed,
            qpos: d.qpos[state * d.nq..(state + 1) * d.nq].to_vec(),
            qvel: d.qvel[state * d.nv..(state + 1) * d.nv].to_vec(),
            actions: d.actions[act..act + length * d.action_dim].to_vec(),
        }
    }
}

/// The graphop-sim jobs that reproduce a variant's stored segments (its recorded seeds and
/// policies on the compiled model): running them gives the same trajectories.
pub fn rollout_jobs(
    task: Task,
    variant: &PreparedVariant,
    data: &VariantDataset,
) -> Vec<RolloutJob> {
    let config = &data.meta.collection;
    data.seeds
        .iter()
        .zip(&data.policy)
        .map(|(&seed, &policy)| RolloutJob {
            task,
            model: variant.model.clone(),
            config: CollectionConfig::env_config(),
            seed,
            noise: config.policies[policy as usize].noise(),
            steps: config.segment_length,
        })
        .collect()
}

/// The graphop-sim jobs that reproduce a pair's stored segments from the first variant's
/// dataset `a_data`.
pub fn paired_jobs(
    task: Task,
    (a, a_data): (&PreparedVariant, &VariantDataset),
    b: &PreparedVariant,
    data: &PairDataset,
) -> Vec<PairedJob> {
    (0..data.seeds.len())
        .map(|i| {
            PairOrigin {
                seed: data.seeds[i],
                segment: data.origin_segment[i] as usize,
                step: data.origin_step[i] as usize,
            }
            .job(task, a, b, a_data)
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// safetensors encoding

struct Array {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn i64_bytes(v: impl IntoIterator<Item = usize>) -> Vec<u8> {
    v.into_iter()
        .flat_map(|x| (x as i64).to_le_bytes())
        .collect()
}
fn u64_bytes(v: &[u64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn push(out: &mut Vec<Array>, name: String, dtype: Dtype, shape: Vec<usize>, bytes: Vec<u8>) {
    out.push(Array {
        name,
        dtype,
        shape,
        bytes,
    });
}

impl SegmentArrays {
    /// Every array of the segments under `prefix`: the trajectories, then the static graph.
    fn arrays(&self, prefix: &str, out: &mut Vec<Array>) {
        self.trajectory_arrays(prefix, out);
        self.static_arrays(prefix, out);
    }

    /// Features, actions, rewards, health, `qpos`, `qvel` and observations per step.
    fn trajectory_arrays(&self, prefix: &str, out: &mut Vec<Array>) {
        let (s, l, k) = (self.segments, self.steps, self.steps + 1);
        let p = |n: &str| format!("{prefix}{n}");
        push(
            out,
            p("node_features"),
            Dtype::F32,
            vec![s, k, self.n_nodes, NODE_FEATURE_DIM],
            f32_bytes(&self.node_features),
        );
        push(
            out,
            p("edge_features"),
            Dtype::F32,
            vec![s, k, self.n_edges, EDGE_FEATURE_DIM],
            f32_bytes(&self.edge_features),
        );
        push(
            out,
            p("actions"),
            Dtype::F64,
            vec![s, l, self.action_dim],
            f64_bytes(&self.actions),
        );
        push(
            out,
            p("rewards"),
            Dtype::F64,
            vec![s, l],
            f64_bytes(&self.rewards),
        );
        push(
            out,
            p("healthy"),
            Dtype::U8,
            vec![s, k],
            self.healthy.iter().map(|&h| u8::from(h)).collect(),
        );
        push(
            out,
            p("qpos"),
            Dtype::F64,
            vec![s, k, self.nq],
            f64_bytes(&self.qpos),
        );
        push(
            out,
            p("qvel"),
            Dtype::F64,
            vec![s, k, self.nv],
            f64_bytes(&self.qvel),
        );
        push(
            out,
            p("observations"),
            Dtype::F64,
            vec![s, k, self.obs_dim],
            f64_bytes(&self.observations),
        );
    }

    /// The static graph: node and edge attributes, edges, actuator edges, node types, root.
    fn static_arrays(&self, prefix: &str, out: &mut Vec<Array>) {
        let p = |n: &str| format!("{prefix}{n}");
        let t = self.statics.topology();
        push(
            out,
            p("static/node_attrs"),
            Dtype::F32,
            vec![t.num_nodes(), NODE_STATIC_DIM],
            f32_bytes(self.statics.node_attrs()),
        );
        push(
            out,
            p("static/edge_attrs"),
            Dtype::F32,
            vec![t.edges().len(), EDGE_STATIC_DIM],
            f32_bytes(self.statics.edge_attrs()),
        );
        push(
            out,
            p("static/edges"),
            Dtype::I64,
            vec![t.edges().len(), 2],
            i64_bytes(t.edges().iter().flat_map(|&(a, b)| [a, b])),
        );
        push(
            out,
            p("static/actuator_edges"),
            Dtype::I64,
            vec![t.actuator_edges().len()],
            i64_bytes(t.actuator_edges().iter().copied()),
        );
        push(
            out,
            p("static/node_type"),
            Dtype::I64,
            vec![t.num_nodes()],
            i64_bytes(t.node_type().iter().copied()),
        );
        push(
            out,
            p("static/root_and_types"),
            Dtype::I64,
            vec![2],
            i64_bytes([t.root(), t.num_types()]),
        );
        // Only a graph with welds has the array, so the other families' files are unchanged.
        if !t.welds().is_empty() {
            push(
                out,
                p("static/welds"),
                Dtype::I64,
                vec![t.welds().len()],
                i64_bytes(t.welds().iter().copied()),
            );
        }
    }
}

fn checksum(meta_json: &str, arrays: &mut [(String, Dtype, Vec<usize>, &[u8])]) -> String {
    arrays.sort_by(|a, b| a.0.cmp(&b.0));
    let mut h = Sha256::new();
    h.update((meta_json.len() as u64).to_le_bytes());
    h.update(meta_json.as_bytes());
    for (name, dtype, shape, bytes) in arrays.iter() {
        h.update((name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update(format!("{dtype:?}").as_bytes());
        for d in shape {
            h.update((*d as u64).to_le_bytes());
        }
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

const META_KEY: &str = "graphop.metadata";
const CHECKSUM_KEY: &str = "graphop.checksum";

fn encode(meta: &DatasetMeta, arrays: Vec<Array>) -> Vec<u8> {
    let meta_json = serde_json::to_string(meta).expect("metadata always serializes");
    let mut views: Vec<(String, Dtype, Vec<usize>, &[u8])> = arrays
        .iter()
        .map(|a| (a.name.clone(), a.dtype, a.shape.clone(), a.bytes.as_slice()))
        .collect();
    let sum = checksum(&meta_json, &mut views);
    let info = HashMap::from([
        (META_KEY.to_string(), meta_json),
        (CHECKSUM_KEY.to_string(), sum),
    ]);
    let tensors: Vec<(String, safetensors::tensor::TensorView<'_>)> = arrays
        .iter()
        .map(|a| {
            let view = safetensors::tensor::TensorView::new(a.dtype, a.shape.clone(), &a.bytes)
                .expect("shapes match the data by construction");
            (a.name.clone(), view)
        })
        .collect();
    let mut bytes =
        safetensors::serialize(tensors, Some(info)).expect("a dataset always serializes");
    sort_header(&mut bytes);
    bytes
}

/// safetensors writes its metadata map in `HashMap` order, which differs between processes;
/// the header re-serialized through serde_json's key-sorted map (same length, the space
/// padding kept) makes a file's bytes a function of its contents only.
fn sort_header(bytes: &mut [u8]) {
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("an 8-byte length")) as usize;
    let text = std::str::from_utf8(&bytes[8..8 + n]).expect("safetensors writes UTF-8");
    let header: serde_json::Value =
        serde_json::from_str(text.trim_end()).expect("safetensors writes JSON");
    let sorted = serde_json::to_string(&header).expect("JSON serializes");
    bytes[8..8 + sorted.len()].copy_from_slice(sorted.as_bytes());
    bytes[8 + sorted.len()..8 + n].fill(b' ');
}

/// A parsed, checksum-verified dataset file.
struct Decoded<'a> {
    path: PathBuf,
    meta: DatasetMeta,
    tensors: SafeTensors<'a>,
}

fn decode<'a>(path: &Path, bytes: &'a [u8]) -> Result<Decoded<'a>, SplitsError> {
    let corrupt = |reason: String| SplitsError::CorruptDataset {
        path: path.to_path_buf(),
        reason,
    };
    let (_, header) =
        SafeTensors::read_metadata(bytes).map_err(|e| corrupt(format!("safetensors: {e}")))?;
    let info = header
        .metadata()
        .as_ref()
        .ok_or_else(|| corrupt("no metadata header".into()))?;
    let meta_json = info
        .get(META_KEY)
        .ok_or_else(|| corrupt(format!("no `{META_KEY}`")))?;
    let stored = info
        .get(CHECKSUM_KEY)
        .ok_or_else(|| corrupt(format!("no `{CHECKSUM_KEY}`")))?;
    let tensors =
        SafeTensors::deserialize(bytes).map_err(|e| corrupt(format!("safetensors: {e}")))?;
    let mut views: Vec<(String, Dtype, Vec<usize>, &[u8])> = tensors
        .iter()
        .map(|(n, v)| (n.to_string(), v.dtype(), v.shape().to_vec(), v.data()))
        .collect();
    let actual = checksum(meta_json, &mut views);
    if &actual != stored {
        return Err(corrupt(format!(
            "checksum mismatch (stored {stored}, computed {actual})"
        )));
    }
    let meta: DatasetMeta =
        serde_json::from_str(meta_json).map_err(|e| corrupt(format!("metadata: {e}")))?;
    if meta.format != FORMAT {
        return Err(corrupt(format!(
            "format `{}`, expected `{FORMAT}`",
            meta.format
        )));
    }
    Ok(Decoded {
        path: path.to_path_buf(),
        meta,
        tensors,
    })
}

impl Decoded<'_> {
    fn corrupt(&self, reason: String) -> SplitsError {
        SplitsError::CorruptDataset {
            path: self.path.clone(),
            reason,
        }
    }

    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<&[u8], SplitsError> {
        let t = self
            .tensors
            .tensor(name)
            .map_err(|e| self.corrupt(format!("tensor `{name}`: {e}")))?;
        if t.dtype() != dtype || t.shape() != shape {
            return Err(self.corrupt(format!(
                "tensor `{name}` is {:?} {:?}, expected {dtype:?} {shape:?}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok(t.data())
    }

    fn shape(&self, name: &str) -> Result<Vec<usize>, SplitsError> {
        Ok(self
            .tensors
            .tensor(name)
            .map_err(|e| self.corrupt(format!("tensor `{name}`: {e}")))?
            .shape()
            .to_vec())
    }

    fn f32s(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, SplitsError> {
        Ok(self
            .raw(name, Dtype::F32, shape)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    }
    fn f64s(&self, name: &str, shape: &[usize]) -> Result<Vec<f64>, SplitsError> {
        Ok(self
            .raw(name, Dtype::F64, shape)?
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect())
    }
    fn u64s(&self, name: &str, shape: &[usize]) -> Result<Vec<u64>, SplitsError> {
        Ok(self
            .raw(name, Dtype::U64, shape)?
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect())
    }
    fn indices(&self, name: &str, shape: &[usize]) -> Result<Vec<usize>, SplitsError> {
        self.raw(name, Dtype::I64, shape)?
            .chunks_exact(8)
            .map(|c| {
                let v = i64::from_le_bytes(c.try_into().expect("8 bytes"));
                usize::try_from(v).map_err(|_| self.corrupt(format!("`{name}` holds {v}")))
            })
            .collect()
    }

    fn segments(&self, prefix: &str) -> Result<SegmentArrays, SplitsError> {
        let p = |n: &str| format!("{prefix}{n}");
        let nf = self.shape(&p("node_features"))?;
        let ef = self.shape(&p("edge_features"))?;
        let act = self.shape(&p("actions"))?;
        let qp = self.shape(&p("qpos"))?;
        let qv = self.shape(&p("qvel"))?;
        let ob = self.shape(&p("observations"))?;
        let [s, k, n, _] = nf[..] else {
            return Err(self.corrupt("node_features is not 4-D".into()));
        };
        let (Some(&e), Some(&a), Some(&nq), Some(&nv), Some(&od)) =
            (ef.get(2), act.get(2), qp.get(2), qv.get(2), ob.get(2))
        else {
            return Err(self.corrupt("arrays are not 3-D".into()));
        };
        if k == 0 {
            return Err(self.corrupt("segments have no states".into()));
        }
        let l = k - 1;
        let healthy = self.raw(&p("healthy"), Dtype::U8, &[s, k])?;
        if let Some(bad) = healthy.iter().find(|&&h| h > 1) {
            return Err(self.corrupt(format!("healthy flag {bad}")));
        }
        let edges = self.indices(&p("static/edges"), &[e, 2])?;
        let rt = self.indices(&p("static/root_and_types"), &[2])?;
        let topology = Topology::new(
            n,
            edges.chunks_exact(2).map(|c| (c[0], c[1])).collect(),
            self.indices(&p("static/actuator_edges"), &[a])?,
            rt[0],
            self.indices(&p("static/node_type"), &[n])?,
            rt[1],
        )
        .map_err(|err| self.corrupt(format!("static graph: {err}")))?;
        let topology = match self.tensors.tensor(&p("static/welds")) {
            Ok(w) => {
                let welds = self.indices(&p("static/welds"), &[w.shape()[0]])?;
                topology
                    .with_welds(welds)
                    .map_err(|err| self.corrupt(format!("static graph: {err}")))?
            }
            Err(_) => topology,
        };
        let statics = StaticGraph::new(
            topology,
            self.f32s(&p("static/node_attrs"), &[n, NODE_STATIC_DIM])?,
            self.f32s(&p("static/edge_attrs"), &[e, EDGE_STATIC_DIM])?,
        )
        .map_err(|err| self.corrupt(format!("static graph: {err}")))?;
        Ok(SegmentArrays {
            segments: s,
            steps: l,
            n_nodes: n,
            n_edges: e,
            action_dim: a,
            obs_dim: od,
            nq,
            nv,
            node_features: self.f32s(&p("node_features"), &[s, k, n, NODE_FEATURE_DIM])?,
            edge_features: self.f32s(&p("edge_features"), &[s, k, e, EDGE_FEATURE_DIM])?,
            actions: self.f64s(&p("actions"), &[s, l, a])?,
            rewards: self.f64s(&p("rewards"), &[s, l])?,
            healthy: healthy.iter().map(|&h| h == 1).collect(),
            qpos: self.f64s(&p("qpos"), &[s, k, nq])?,
            qvel: self.f64s(&p("qvel"), &[s, k, nv])?,
            observations: self.f64s(&p("observations"), &[s, k, od])?,
            statics,
        })
    }
}

fn read(path: &Path) -> Result<Vec<u8>, SplitsError> {
    std::fs::read(path).map_err(|source| SplitsError::DatasetIo {
        path: path.to_path_buf(),
        source,
    })
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), SplitsError> {
    // Not flushed to disk: a file torn by a system crash fails its checksum and is collected
    // again, and skipping the flush keeps the pipeline at the simulator's rate.
    write_atomic_with(path, bytes, false).map_err(|source| SplitsError::DatasetIo {
        path: path.to_path_buf(),
        source,
    })
}

/// Appends the per-segment seeds and policy indices that variant and pair files both store.
fn push_provenance(arrays: &mut Vec<Array>, seeds: &[u64], policy: &[u64]) {
    push(
        arrays,
        "seeds".into(),
        Dtype::U64,
        vec![seeds.len()],
        u64_bytes(seeds),
    );
    push(
        arrays,
        "policy".into(),
        Dtype::U64,
        vec![policy.len()],
        u64_bytes(policy),
    );
}

impl VariantDataset {
    /// The file bytes (safetensors with metadata and checksum).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut arrays = Vec::new();
        self.data.arrays("", &mut arrays);
        push_provenance(&mut arrays, &self.seeds, &self.policy);
        encode(&self.meta, arrays)
    }

    /// Parses and verifies file bytes (`path` names the file in errors).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<VariantDataset, SplitsError> {
        let d = decode(path, bytes)?;
        if d.meta.variants.len() != 1 {
            return Err(d.corrupt("a variant file must name one variant".into()));
        }
        let data = d.segments("")?;
        Ok(VariantDataset {
            seeds: d.u64s("seeds", &[data.segments])?,
            policy: d.u64s("policy", &[data.segments])?,
            meta: d.meta.clone(),
            data,
        })
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<(), SplitsError> {
        write(path, &self.to_bytes())
    }

    /// Reads and verifies a file.
    pub fn load(path: &Path) -> Result<VariantDataset, SplitsError> {
        VariantDataset::from_bytes(path, &read(path)?)
    }

    /// The variant's identity.
    pub fn info(&self) -> &VariantInfo {
        &self.meta.variants[0]
    }
}

impl PairDataset {
    /// The file bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut arrays = Vec::new();
        self.first.arrays("a/", &mut arrays);
        self.second.arrays("b/", &mut arrays);
        push_provenance(&mut arrays, &self.seeds, &self.policy);
        for (name, values) in [
            ("origin_segment", &self.origin_segment),
            ("origin_step", &self.origin_step),
        ] {
            let shape = vec![values.len()];
            push(
                &mut arrays,
                name.into(),
                Dtype::U64,
                shape,
                u64_bytes(values),
            );
        }
        encode(&self.meta, arrays)
    }

    /// Parses and verifies file bytes.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<PairDataset, SplitsError> {
        let d = decode(path, bytes)?;
        if d.meta.variants.len() != 2 {
            return Err(d.corrupt("a pair file must name two variants".into()));
        }
        let first = d.segments("a/")?;
        let second = d.segments("b/")?;
        if (first.segments, first.steps, first.action_dim)
            != (second.segments, second.steps, second.action_dim)
        {
            return Err(d.corrupt("the two sides of a pair differ in shape".into()));
        }
        Ok(PairDataset {
            seeds: d.u64s("seeds", &[first.segments])?,
            policy: d.u64s("policy", &[first.segments])?,
            origin_segment: d.u64s("origin_segment", &[first.segments])?,
            origin_step: d.u64s("origin_step", &[first.segments])?,
            meta: d.meta.clone(),
            first,
            second,
        })
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<(), SplitsError> {
        write(path, &self.to_bytes())
    }

    /// Reads and verifies a file.
    pub fn load(path: &Path) -> Result<PairDataset, SplitsError> {
        PairDataset::from_bytes(path, &read(path)?)
    }
}

// ---------------------------------------------------------------------------------------
// the cache

/// The file of a variant's dataset in a cache directory.
pub fn variant_path(dir: &Path, id: &str) -> PathBuf {
    dir.join(format!("{id}.safetensors"))
}

/// The file of a pair's dataset in a cache directory.
pub fn pair_path(dir: &Path, a: &str, b: &str) -> PathBuf {
    dir.join(format!("pair_{a}_{b}.safetensors"))
}

/// Why a cached file cannot be used, or `None` when it can.
fn unusable<T>(
    loaded: &Result<T, SplitsError>,
    meta_of: impl Fn(&T) -> &DatasetMeta,
    expected: &DatasetMeta,
) -> Option<String> {
    match loaded {
        Err(e) => Some(e.to_string()),
        Ok(d) if meta_of(d) != expected => Some(format!(
            "metadata differs (cache key {} vs {})",
            meta_of(d).cache_key,
            expected.cache_key
        )),
        Ok(_) => None,
    }
}

/// The dataset of a variant from the cache directory `dir`: reused when the file parses,
/// its checksum holds and its metadata equals the expected one (same MJCF, config, seed,
/// schema, MuJoCo version, split); otherwise collected and written atomically.
pub fn ensure_variant(
    dir: &Path,
    task: Task,
    family: &str,
    variant: &PreparedVariant,
    config: &CollectionConfig,
) -> Result<(VariantDataset, CacheStatus), SplitsError> {
    let path = variant_path(dir, &variant.info.id);
    let expected = meta(task, family, &[variant], config);
    let status = if path.exists() {
        let loaded = VariantDataset::load(&path);
        match unusable(&loaded, |d| &d.meta, &expected) {
            None => return Ok((loaded?, CacheStatus::Reused)),
            Some(reason) => CacheStatus::Regenerated(reason),
        }
    } else {
        CacheStatus::Collected
    };
    let data = collect_variant(task, family, variant, config)?;
    data.save(&path)?;
    Ok((data, status))
}

/// The paired dataset of two variants from the cache (as [`ensure_variant`]); `a_data` is
/// the first variant's dataset, whose states the pairs start from.
pub fn ensure_pair(
    dir: &Path,
    task: Task,
    family: &str,
    (a, a_data): (&PreparedVariant, &VariantDataset),
    b: &PreparedVariant,
    config: &CollectionConfig,
) -> Result<(PairDataset, CacheStatus), SplitsError> {
    let path = pair_path(dir, &a.info.id, &b.info.id);
    let expected = meta(task, family, &[a, b], config);
    let status = if path.exists() {
        let loaded = PairDataset::load(&path);
        match unusable(&loaded, |d| &d.meta, &expected) {
            None => return Ok((loaded?, CacheStatus::Reused)),
            Some(reason) => CacheStatus::Regenerated(reason),
        }
    } else {
        CacheStatus::Collected
    };
    let data = collect_pair(task, family, (a, a_data), b, config)?;
    data.save(&path)?;
    Ok((data, status))
}

/// The pairs of distinct variants (indices into `count` training variants) that get paired
/// segments: every pair in order when `config.paired_pairs` is absent, else that many draws
/// from the collection seed, without repeats while distinct pairs remain.
pub fn plan_pairs(count: usize, config: &CollectionConfig) -> Vec<(usize, usize)> {
    if count < 2 {
        return Vec::new();
    }
    let total = count * (count - 1) / 2;
    let Some(wanted) = config.paired_pairs else {
        return (0..count)
            .flat_map(|a| (a + 1..count).map(move |b| (a, b)))
            .collect();
    };
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(7);
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    while pairs.len() < wanted.min(total) {
        let a = rng.random_range(0..count);
        let b = rng.random_range(0..count - 1);
        let b = if b >= a { b + 1 } else { b };
        let p = (a.min(b), a.max(b));
        if !pairs.contains(&p) {
            pairs.push(p);
        }
    }
    pairs
}

/// The loaded datasets of some splits of one family.
#[derive(Debug, Clone, Default)]
pub struct Datasets {
    /// One dataset per variant, in split-set order.
    pub variants: Vec<VariantDataset>,
    /// Paired datasets between training variants.
    pub pairs: Vec<PairDataset>,
    /// Files reused from the cache.
    pub reused: usize,
    /// Files collected (absent before).
    pub collected: usize,
    /// Files regenerated, with the reason each was unusable.
    pub regenerated: Vec<(PathBuf, String)>,
    /// Environment steps simulated by this call (collected and regenerated files).
    pub simulated_steps: usize,
}

impl Datasets {
    /// Ensures the datasets of every variant of `splits` in `set` (and the pairs of its
    /// training splits among them) under `dir`, in parallel over variants.
    pub fn ensure(
        dir: &Path,
        fm: &FamilyModel,
        set: &crate::generate::SplitSet,
        splits: &[Split],
        config: &CollectionConfig,
    ) -> Result<Datasets, SplitsError> {
        Self::ensure_reporting(dir, fm, set, splits, config, |_, _| {})
    }

    /// [`Datasets::ensure`], calling `on_file(0, total)` before the first file (a variant's or
    /// a pair's dataset) and `on_file(done, total)` each time one is ready, reused or
    /// collected, from the thread that made it ready.
    pub fn ensure_reporting(
        dir: &Path,
        fm: &FamilyModel,
        set: &crate::generate::SplitSet,
        splits: &[Split],
        config: &CollectionConfig,
        on_file: impl Fn(usize, usize) + Sync,
    ) -> Result<Datasets, SplitsError> {
        config.validate()?;
        let task = fm.task();
        let chosen: Vec<&Variant> = set
            .variants
            .iter()
            .filter(|v| splits.contains(&v.split))
            .collect();
        let prepared: Vec<PreparedVariant> = chosen
            .par_iter()
            .map(|v| PreparedVariant::new(fm, v))
            .collect::<Result<_, _>>()?;
        let pairs: usize = splits
            .iter()
            .filter(|s| s.is_training())
            .map(|s| {
                let members = prepared.iter().filter(|p| p.info.split == *s).count();
                plan_pairs(members, config).len()
            })
            .sum();
        let (done, total) = (AtomicUsize::new(0), prepared.len() + pairs);
        let ready = || on_file(done.fetch_add(1, Ordering::Relaxed) + 1, total);
        on_file(0, total);
        let results: Vec<(VariantDataset, CacheStatus)> = prepared
            .par_iter()
            .map(|p| ensure_variant(dir, task, fm.family(), p, config).inspect(|_| ready()))
            .collect::<Result<_, _>>()?;
        let jobs = pair_jobs(splits, &prepared, &results, config);
        let pair_results: Vec<(PairDataset, CacheStatus)> = jobs
            .par_iter()
            .map(|&(a, b)| ensure_pair(dir, task, fm.family(), a, b, config).inspect(|_| ready()))
            .collect::<Result<_, _>>()?;
        Ok(Datasets::tallied(dir, config, results, pair_results))
    }

    /// The datasets with the count of reused, collected and regenerated files and the
    /// steps simulated.
    fn tallied(
        dir: &Path,
        config: &CollectionConfig,
        results: Vec<(VariantDataset, CacheStatus)>,
        pair_results: Vec<(PairDataset, CacheStatus)>,
    ) -> Datasets {
        let mut out = Datasets::default();
        let mut tally = |status: CacheStatus, path: PathBuf, steps: usize| match status {
            CacheStatus::Reused => out.reused += 1,
            CacheStatus::Collected => {
                out.collected += 1;
                out.simulated_steps += steps;
            }
            CacheStatus::Regenerated(reason) => {
                out.regenerated.push((path, reason));
                out.simulated_steps += steps;
            }
        };
        let mut variants = Vec::new();
        for (d, status) in results {
            tally(
                status,
                variant_path(dir, &d.info().id),
                config.segments_per_variant * config.segment_length,
            );
            variants.push(d);
        }
        let mut pairs = Vec::new();
        for (d, status) in pair_results {
            let path = pair_path(dir, &d.meta.variants[0].id, &d.meta.variants[1].id);
            tally(
                status,
                path,
                2 * config.paired_segments_per_pair * config.paired_segment_length,
            );
            pairs.push(d);
        }
        out.variants = variants;
        out.pairs = pairs;
        out
    }

    /// The datasets of one split.
    pub fn split(&self, split: Split) -> impl Iterator<Item = &VariantDataset> {
        self.variants
            .iter()
            .filter(move |d| d.info().split == split)
    }
}

/// The paired jobs of the training splits: each planned pair of a split's members, as the
/// first member (prepared, with its dataset) and the second's prepared variant.
fn pair_jobs<'a>(
    splits: &[Split],
    prepared: &'a [PreparedVariant],
    results: &'a [(VariantDataset, CacheStatus)],
    config: &CollectionConfig,
) -> Vec<(
    (&'a PreparedVariant, &'a VariantDataset),
    &'a PreparedVariant,
)> {
    let mut jobs = Vec::new();
    for split in splits.iter().filter(|s| s.is_training()) {
        let members: Vec<(&PreparedVariant, &VariantDataset)> = prepared
            .iter()
            .zip(results)
            .filter(|(p, _)| p.info.split == *split)
            .map(|(p, (d, _))| (p, d))
            .collect();
        for (a, b) in plan_pairs(members.len(), config) {
            jobs.push((members[a], members[b].0));
        }
    }
    jobs
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::family_model::tests::models_dir;
    use crate::generate::{SplitSpec, generate};
    use crate::table::tests::shipped;

    pub(crate) fn tiny_config() -> CollectionConfig {
        CollectionConfig::new(3, 6, 2, 2, 11)
    }

    pub(crate) fn tiny_set(family: &str) -> (FamilyModel, crate::generate::SplitSet) {
        let table = shipped();
        let fm = FamilyModel::load(&table, family, models_dir()).unwrap();
        let spec = SplitSpec {
            lhs_restarts: 1,
            lhs_iterations_per_point: 20,
            ..SplitSpec::new(3, 0, 1, 0, 0, 0)
        };
        let set = generate(&table, family, &spec, 5).unwrap();
        (fm, set)
    }

    pub(crate) fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("graphop-ds-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn prepared(fm: &FamilyModel, set: &crate::generate::SplitSet, i: usize) -> PreparedVariant {
        PreparedVariant::new(fm, &set.variants[i]).unwrap()
    }

    #[test]
    fn collection_is_deterministic_and_round_trips() {
        let (fm, set) = tiny_set("hopper");
        let p = prepared(&fm, &set, 0);
        let config = tiny_config();
        let a = collect_variant(Task::Hopper, "hopper", &p, &config).unwrap();
        let b = collect_variant(Task::Hopper, "hopper", &p, &config).unwrap();
        assert_eq!(a, b);
        let d = &a.data;
        assert_eq!((d.segments, d.steps, d.n_nodes, d.n_edges), (3, 6, 4, 3));
        assert_eq!(d.node_features.len(), 3 * 7 * 4 * NODE_FEATURE_DIM);
        assert_eq!(a.policy, [0, 1, 2]);
        // qpos[1..] and qvel (clipped) are the observation.
        let obs = &d.observations[..d.obs_dim];
        assert_eq!(&obs[..d.nq - 1], &d.qpos[1..d.nq]);
        let back = VariantDataset::from_bytes(Path::new("x"), &a.to_bytes()).unwrap();
        assert_eq!(back, a);
        // The recorded seeds and policies reproduce the stored segments.
        let replayed: Vec<Trajectory> = graphop_sim::collect(&rollout_jobs(Task::Hopper, &p, &a))
            .into_iter()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(
            SegmentArrays::from_trajectories(&replayed, p.statics.clone()),
            a.data
        );
        let other = CollectionConfig { seed: 12, ..config };
        let c = collect_variant(Task::Hopper, "hopper", &p, &other).unwrap();
        assert_ne!(c.data.actions, a.data.actions);
        assert_ne!(c.meta.cache_key, a.meta.cache_key);
    }

    /// Ant's datasets: 13 nodes joined by 12 edges (4 welds, kept through the file), and
    /// the observation without its contact forces (`qpos[2..]`, `qvel`: 27 columns).
    #[test]
    fn ant_datasets_keep_their_welds_and_omit_contact_forces() {
        let (fm, set) = tiny_set("ant");
        let p = prepared(&fm, &set, 0);
        let a = collect_variant(Task::Ant, "ant", &p, &tiny_config()).unwrap();
        let d = &a.data;
        assert_eq!(
            (d.n_nodes, d.n_edges, d.nq, d.nv, d.obs_dim),
            (13, 12, 15, 14, 27)
        );
        assert_eq!(a.meta.observation_omits.as_deref(), Some("cfrc_ext"));
        assert_eq!(d.statics.topology().welds(), [0, 3, 6, 9]);
        let obs = &d.observations[..d.obs_dim];
        assert_eq!(&obs[..13], &d.qpos[2..15]);
        assert_eq!(&obs[13..], &d.qvel[..14]);
        let back = VariantDataset::from_bytes(Path::new("x"), &a.to_bytes()).unwrap();
        assert_eq!(back, a);
        assert_eq!(back.data.statics.topology().welds(), [0, 3, 6, 9]);
    }

    #[test]
    fn pairs_start_at_aligned_states_of_the_first_variants_segments() {
        let (fm, set) = tiny_set("walker2d");
        let (a, b) = (prepared(&fm, &set, 0), prepared(&fm, &set, 1));
        let config = CollectionConfig {
            paired_segment_length: 2,
            ..tiny_config()
        };
        let a_data = collect_variant(Task::Walker2d, "walker2d", &a, &config).unwrap();
        let pair = collect_pair(Task::Walker2d, "walker2d", (&a, &a_data), &b, &config).unwrap();
        assert_eq!((pair.first.segments, pair.first.steps), (2, 2));
        assert_eq!(pair.first.actions, pair.second.actions);
        assert_ne!(pair.first.qpos, pair.second.qpos);
        let (nq, nv, d) = (pair.first.nq, pair.first.nv, &a_data.data);
        for i in 0..pair.first.segments {
            // The first side starts exactly at the recorded state and replays its actions.
            let state = pair.origin_segment[i] as usize * d.states() + pair.origin_step[i] as usize;
            let start = i * pair.first.states();
            assert_eq!(
                pair.first.qpos[start * nq..(start + 1) * nq],
                d.qpos[state * nq..(state + 1) * nq]
            );
            // The second side: the same joint angles and velocities (walker2d's qpos0 joint
            // angles are zero), the root at its own offset.
            assert_eq!(
                pair.first.qpos[start * nq + 2..(start + 1) * nq],
                pair.second.qpos[start * nq + 2..(start + 1) * nq]
            );
            assert_eq!(
                pair.first.qvel[start * nv..(start + 1) * nv],
                pair.second.qvel[start * nv..(start + 1) * nv]
            );
        }
        assert!(
            pair.origin_step.iter().any(|&k| k > 0),
            "starts are drawn along the segments, not only at resets: {:?}",
            pair.origin_step
        );
        let back = PairDataset::from_bytes(Path::new("p"), &pair.to_bytes()).unwrap();
        assert_eq!(back, pair);
        let jobs = paired_jobs(Task::Walker2d, (&a, &a_data), &b, &pair);
        let (ra, rb): (Vec<Trajectory>, Vec<Trajectory>) = graphop_sim::collect_paired(&jobs)
            .into_iter()
            .map(Result::unwrap)
            .unzip();
        assert_eq!(
            SegmentArrays::from_trajectories(&ra, a.statics.clone()),
            pair.first
        );
        assert_eq!(
            SegmentArrays::from_trajectories(&rb, b.statics.clone()),
            pair.second
        );
    }

    #[test]
    fn all_pairs_unless_a_number_is_asked() {
        assert_eq!(plan_pairs(3, &tiny_config()).len(), 2);
        let ten = plan_pairs(3, &CollectionConfig::new(1, 1, 10, 1, 0));
        assert_eq!(ten.len(), 3, "at most the distinct pairs");
        let all = CollectionConfig {
            paired_pairs: None,
            ..tiny_config()
        };
        assert_eq!(
            plan_pairs(4, &all),
            [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
        );
        let none = CollectionConfig {
            paired_pairs: Some(0),
            ..tiny_config()
        };
        assert!(plan_pairs(4, &none).is_empty());
    }

    #[test]
    fn regression_a_dataset_file_is_a_function_of_its_contents() {
        // Every encode builds a fresh HashMap (its own random order) for the metadata.
        let (fm, set) = tiny_set("hopper");
        let p = prepared(&fm, &set, 0);
        let data = collect_variant(Task::Hopper, "hopper", &p, &tiny_config()).unwrap();
        let first = data.to_bytes();
        for _ in 0..20 {
            assert_eq!(data.to_bytes(), first);
        }
        let back = VariantDataset::from_bytes(Path::new("v"), &first).unwrap();
        assert_eq!(back, data);
    }

    #[test]
    fn every_bit_flip_and_truncation_is_detected() {
        let (fm, set) = tiny_set("hopper");
        let p = prepared(&fm, &set, 0);
        let config = CollectionConfig::new(1, 2, 0, 0, 3);
        let bytes = collect_variant(Task::Hopper, "hopper", &p, &config)
            .unwrap()
            .to_bytes();
        let path = Path::new("t.safetensors");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..400 {
            let mut bad = bytes.clone();
            let i = rng.random_range(0..bad.len());
            bad[i] ^= 1 << rng.random_range(0..8);
            assert!(
                VariantDataset::from_bytes(path, &bad).is_err(),
                "flip at byte {i} of {} went unnoticed",
                bytes.len()
            );
        }
        for cut in [0, 7, 8, 100, bytes.len() / 2, bytes.len() - 1] {
            assert!(matches!(
                VariantDataset::from_bytes(path, &bytes[..cut]),
                Err(SplitsError::CorruptDataset { .. })
            ));
        }
    }

    #[test]
    fn cache_reuses_only_matching_files_and_regenerates_broken_ones() {
        let (fm, set) = tiny_set("hopper");
        let dir = temp_dir("cache");
        let config = tiny_config();
        let splits = [Split::Train];
        let first = Datasets::ensure(&dir, &fm, &set, &splits, &config).unwrap();
        assert_eq!((first.collected, first.reused), (3 + 2, 0));
        // 3 variants x 3 segments x 6 steps, 2 pairs x 2 one-step segments x 2 sides.
        assert_eq!(first.simulated_steps, 3 * 3 * 6 + 2 * 2 * 2);
        let reports = std::sync::Mutex::new(Vec::new());
        let again = Datasets::ensure_reporting(&dir, &fm, &set, &splits, &config, |done, total| {
            reports.lock().unwrap().push((done, total));
        })
        .unwrap();
        assert_eq!((again.collected, again.reused), (0, 5));
        let mut reports = reports.into_inner().unwrap();
        reports.sort_unstable();
        assert_eq!(reports, (0..=5).map(|k| (k, 5)).collect::<Vec<_>>());
        assert_eq!(again.variants, first.variants);
        assert_eq!(again.pairs, first.pairs);
        // Truncate one file, flip a byte of another: both are regenerated, never used.
        let v0 = variant_path(&dir, &set.variants[0].id);
        let v1 = variant_path(&dir, &set.variants[1].id);
        let bytes = std::fs::read(&v0).unwrap();
        std::fs::write(&v0, &bytes[..bytes.len() - 10]).unwrap();
        let mut bytes = std::fs::read(&v1).unwrap();
        let n = bytes.len();
        bytes[n - 3] ^= 0x10;
        std::fs::write(&v1, &bytes).unwrap();
        let repaired = Datasets::ensure(&dir, &fm, &set, &splits, &config).unwrap();
        assert_eq!(repaired.regenerated.len(), 2, "{:?}", repaired.regenerated);
        assert!(
            repaired
                .regenerated
                .iter()
                .any(|(_, r)| r.contains("checksum"))
        );
        assert_eq!(repaired.variants, first.variants);
        assert!(VariantDataset::load(&v0).is_ok() && VariantDataset::load(&v1).is_ok());
        // A different config is a different key: regenerated, not reused.
        let other = CollectionConfig {
            segment_length: 5,
            ..config.clone()
        };
        let changed = Datasets::ensure(&dir, &fm, &set, &splits, &other).unwrap();
        assert_eq!(changed.reused, 0);
        assert_eq!(changed.regenerated.len(), 5);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn config_is_validated() {
        let bad = CollectionConfig {
            policies: vec![],
            ..tiny_config()
        };
        assert!(matches!(
            bad.validate(),
            Err(SplitsError::CollectionConfig {
                field: "policies",
                ..
            })
        ));
        let bad = CollectionConfig {
            policies: vec![ExplorationPolicy::OrnsteinUhlenbeck {
                rho: 1.5,
                sigma: 0.1,
            }],
            ..tiny_config()
        };
        assert!(bad.validate().is_err());
        let text = toml::to_string(&tiny_config()).unwrap();
        assert_eq!(
            CollectionConfig::from_toml(&text, "c.toml").unwrap(),
            tiny_config()
        );
        let err = CollectionConfig::from_toml("segments_per_variant = 1\nbogus = 2", "c.toml");
        assert!(matches!(err, Err(SplitsError::CollectionConfig { .. })));
    }
}
