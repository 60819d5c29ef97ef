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

mod cache;
mod collect;
mod config;
mod format;

pub use cache::Datasets;
#[cfg(test)]
use cache::{plan_pairs, variant_path};
use collect::meta;
pub use collect::{PreparedVariant, collect_pair, collect_variant, paired_jobs, rollout_jobs};
pub use config::{CollectionConfig, ExplorationPolicy};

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
    /// Links appended to each distal chain (`topology` split); absent when 0.
    #[serde(default, skip_serializing_if = "crate::is_zero")]
    pub extra_links: u32,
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
