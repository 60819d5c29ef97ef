//! Training data for world models: graphop-morph's [`SegmentSource`] over the loaded
//! datasets of one training split, and the split's normalizers.
//!
//! A batch draws each segment independently from the seed: a variant uniformly (so batches
//! mix morphologies), one of its segments uniformly, and a start step uniformly among those
//! leaving `horizon` steps. Paired batches draw a pair file and one of its paired segments,
//! whole: both sides start at one state at the aligned pose and share the actions. Datasets are collected with
//! health termination off, so a segment continues past unhealthy states; its `terminated`
//! flag says where gymnasium would have terminated (the task's health rule at the next state).

use std::path::Path;

use graphop_morph::{PairedSegmentBatch, Segment, SegmentBatch, SegmentSource, StaticGraph};
use graphop_sim::{EDGE_FEATURE_DIM, NODE_FEATURE_DIM, Task, TaskSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::{Datasets, PairDataset, SegmentArrays, VariantDataset};
use crate::error::SplitsError;
use crate::fsio::write_atomic;
use crate::normalizer::{Normalizer, Tagged, training_blocks};
use crate::variant::Split;

/// Segments of one training split, served as [`SegmentBatch`]es.
#[derive(Debug, Clone)]
pub struct DatasetSource {
    spec: TaskSpec,
    split: Split,
    variants: Vec<VariantDataset>,
    pairs: Vec<PairDataset>,
}

/// One segment `[start, start + horizon]` of stored segment `index` of `arrays`, as
/// graphop-morph's [`Segment`] of graph `graph` (the training batches and the benchmark's
/// open-loop evaluation both cut their segments here).
#[allow(clippy::cast_possible_truncation)] // the model computes in f32
pub fn segment(
    spec: &TaskSpec,
    arrays: &SegmentArrays,
    index: usize,
    start: usize,
    horizon: usize,
    graph: usize,
) -> Segment {
    let (k, n, e, a, od) = (
        arrays.states(),
        arrays.n_nodes,
        arrays.n_edges,
        arrays.action_dim,
        arrays.obs_dim,
    );
    let states = start..=start + horizon;
    let row = |t: usize| index * k + t;
    let step = |t: usize| index * arrays.steps + t;
    let mut node_features = Vec::with_capacity((horizon + 1) * n * NODE_FEATURE_DIM);
    let mut edge_state = Vec::with_capacity((horizon + 1) * e * 2);
    let mut observations = Vec::with_capacity((horizon + 1) * od);
    let mut healthy = Vec::with_capacity(horizon + 1);
    for t in states {
        let r = row(t);
        node_features.extend_from_slice(
            &arrays.node_features[r * n * NODE_FEATURE_DIM..(r + 1) * n * NODE_FEATURE_DIM],
        );
        for edge in arrays.edge_features[r * e * EDGE_FEATURE_DIM..(r + 1) * e * EDGE_FEATURE_DIM]
            .chunks_exact(EDGE_FEATURE_DIM)
        {
            edge_state.extend_from_slice(&edge[..2]);
        }
        observations.extend(
            arrays.observations[r * od..(r + 1) * od]
                .iter()
                .map(|&v| v as f32),
        );
        healthy.push(arrays.healthy[r]);
    }
    let mut actions = Vec::with_capacity(horizon * a);
    let mut rewards = Vec::with_capacity(horizon);
    for t in start..start + horizon {
        let s = step(t);
        actions.extend(arrays.actions[s * a..(s + 1) * a].iter().map(|&v| v as f32));
        rewards.push(arrays.rewards[s] as f32);
    }
    let terminated = healthy[1..]
        .iter()
        .map(|&h| spec.terminated(h, true))
        .collect();
    Segment {
        graph,
        node_features,
        edge_state,
        actions,
        rewards,
        terminated,
        healthy,
        observations,
    }
}

/// Maps variant indices to positions in the batch's statics, in order of first use.
struct Statics {
    used: Vec<usize>,
    graphs: Vec<StaticGraph>,
}

impl Statics {
    fn new() -> Statics {
        Statics {
            used: Vec::new(),
            graphs: Vec::new(),
        }
    }
    fn index(&mut self, key: usize, graph: &StaticGraph) -> usize {
        if let Some(i) = self.used.iter().position(|&u| u == key) {
            return i;
        }
        self.used.push(key);
        self.graphs.push(graph.clone());
        self.used.len() - 1
    }
}

impl DatasetSource {
    /// The source over the datasets of `split` (a training split) among `datasets`, with
    /// `task`'s health rule for the termination flags. Test-split datasets are left out.
    pub fn new(
        datasets: &Datasets,
        split: Split,
        task: Task,
    ) -> Result<DatasetSource, SplitsError> {
        if !split.is_training() {
            return Err(SplitsError::Request(format!(
                "a segment source serves a training split, not `{split}`"
            )));
        }
        let variants: Vec<VariantDataset> = datasets.split(split).cloned().collect();
        if variants.is_empty() {
            return Err(SplitsError::Request(format!(
                "no `{split}` datasets loaded"
            )));
        }
        let pairs = datasets
            .pairs
            .iter()
            .filter(|p| p.meta.variants.iter().all(|v| v.split == split))
            .cloned()
            .collect();
        Ok(DatasetSource {
            spec: task.spec(),
            split,
            variants,
            pairs,
        })
    }

    /// The training split served.
    pub fn split(&self) -> Split {
        self.split
    }

    /// Number of variants.
    pub fn num_variants(&self) -> usize {
        self.variants.len()
    }

    /// Number of pair datasets.
    pub fn num_pairs(&self) -> usize {
        self.pairs.len()
    }

    fn check(&self, batch_size: usize, horizon: usize, steps: usize) -> Result<(), SplitsError> {
        if batch_size == 0 || horizon == 0 {
            return Err(SplitsError::Request(
                "batch size and horizon must be at least 1".into(),
            ));
        }
        if horizon > steps {
            return Err(SplitsError::Request(format!(
                "horizon {horizon} exceeds the segment length {steps} of the datasets"
            )));
        }
        Ok(())
    }
}

impl SegmentSource for DatasetSource {
    type Error = SplitsError;

    fn next_batch(
        &mut self,
        seed: u64,
        batch_size: usize,
        horizon: usize,
    ) -> Result<SegmentBatch, SplitsError> {
        let steps = self
            .variants
            .iter()
            .map(|v| v.data.steps)
            .min()
            .unwrap_or(0);
        self.check(batch_size, horizon, steps)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut statics = Statics::new();
        let mut segments = Vec::with_capacity(batch_size);
        for _ in 0..batch_size {
            let v = rng.random_range(0..self.variants.len());
            let d = &self.variants[v].data;
            let s = rng.random_range(0..d.segments);
            let start = rng.random_range(0..=d.steps - horizon);
            let g = statics.index(v, &d.statics);
            segments.push(segment(&self.spec, d, s, start, horizon, g));
        }
        let obs_dim = self.variants[0].data.obs_dim;
        SegmentBatch::from_segments(statics.graphs, &segments, horizon, obs_dim)
            .map_err(|e| SplitsError::Request(format!("packing a batch: {e}")))
    }

    fn next_paired_batch(
        &mut self,
        seed: u64,
        batch_size: usize,
    ) -> Result<Option<PairedSegmentBatch>, SplitsError> {
        if self.pairs.is_empty() {
            return Ok(None);
        }
        let horizon = self.pairs[0].first.steps;
        if self.pairs.iter().any(|p| p.first.steps != horizon) {
            return Err(SplitsError::Request(
                "paired segments of different lengths in one source".into(),
            ));
        }
        self.check(batch_size, horizon, horizon)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut sa, mut sb) = (Statics::new(), Statics::new());
        let (mut first, mut second) = (Vec::new(), Vec::new());
        for _ in 0..batch_size {
            let p = rng.random_range(0..self.pairs.len());
            let pair = &self.pairs[p];
            let s = rng.random_range(0..pair.first.segments);
            let ga = sa.index(p, &pair.first.statics);
            let gb = sb.index(p, &pair.second.statics);
            first.push(segment(&self.spec, &pair.first, s, 0, horizon, ga));
            second.push(segment(&self.spec, &pair.second, s, 0, horizon, gb));
        }
        let obs_dim = self.pairs[0].first.obs_dim;
        let pack = |statics: Statics, segs: &[Segment]| {
            SegmentBatch::from_segments(statics.graphs, segs, horizon, obs_dim)
                .map_err(|e| SplitsError::Request(format!("packing a paired batch: {e}")))
        };
        Ok(Some(PairedSegmentBatch {
            first: pack(sa, &first)?,
            second: pack(sb, &second)?,
        }))
    }
}

/// The per-feature normalizers of one training split: node features, joint-edge features and
/// gymnasium observations (the last is the std of the H-step error metric).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetNormalizers {
    /// The training split they were fitted on.
    pub split: Split,
    /// Node features (`NODE_FEATURE_DIM` columns).
    pub node: Normalizer,
    /// Joint-edge features (`EDGE_FEATURE_DIM` columns).
    pub edge: Normalizer,
    /// gymnasium observations.
    pub observation: Normalizer,
}

/// A dataset's split, node and edge features widened to f64, observations and their width.
type Widened<'a> = (Split, Vec<f64>, Vec<f64>, &'a [f64], usize);

impl DatasetNormalizers {
    /// Fits on the datasets of `training` among datasets of any splits; the others are left
    /// out by [`training_blocks`], so test-split data cannot change the result.
    pub fn fit<'a>(
        datasets: impl IntoIterator<Item = &'a VariantDataset>,
        training: Split,
    ) -> Result<DatasetNormalizers, SplitsError> {
        let owned: Vec<Widened<'_>> = datasets
            .into_iter()
            .map(|d| {
                let nodes = d.data.node_features.iter().map(|&v| f64::from(v)).collect();
                let edges = d.data.edge_features.iter().map(|&v| f64::from(v)).collect();
                (
                    d.info().split,
                    nodes,
                    edges,
                    d.data.observations.as_slice(),
                    d.data.obs_dim,
                )
            })
            .collect();
        let (mut node, mut edge, mut obs) = (Vec::new(), Vec::new(), Vec::new());
        for (split, nodes, edges, observations, width) in &owned {
            node.push(Tagged::new(*split, NODE_FEATURE_DIM, nodes)?);
            edge.push(Tagged::new(*split, EDGE_FEATURE_DIM, edges)?);
            obs.push(Tagged::new(*split, *width, observations)?);
        }
        Ok(DatasetNormalizers {
            split: training,
            node: Normalizer::fit(training_blocks(node, training)?)?,
            edge: Normalizer::fit(training_blocks(edge, training)?)?,
            observation: Normalizer::fit(training_blocks(obs, training)?)?,
        })
    }

    /// The file name next to the datasets: `normalizers_<split>.json`.
    pub fn file_name(split: Split) -> String {
        format!("normalizers_{split}.json")
    }

    /// Writes `dir/normalizers_<split>.json` atomically.
    pub fn save(&self, dir: &Path) -> Result<(), SplitsError> {
        let path = dir.join(DatasetNormalizers::file_name(self.split));
        let mut text = serde_json::to_string_pretty(self).expect("normalizers serialize");
        text.push('\n');
        write_atomic(&path, text.as_bytes())
            .map_err(|source| SplitsError::DatasetIo { path, source })
    }

    /// Reads `dir/normalizers_<split>.json`.
    pub fn load(dir: &Path, split: Split) -> Result<DatasetNormalizers, SplitsError> {
        let path = dir.join(DatasetNormalizers::file_name(split));
        let text = std::fs::read_to_string(&path).map_err(|source| SplitsError::DatasetIo {
            path: path.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| SplitsError::CorruptDataset {
            path,
            reason: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::tests::{temp_dir, tiny_config, tiny_set};

    fn loaded(tag: &str, splits: &[Split]) -> (Datasets, std::path::PathBuf) {
        let (fm, set) = tiny_set("hopper");
        let dir = temp_dir(tag);
        (
            Datasets::ensure(&dir, &fm, &set, splits, &tiny_config()).unwrap(),
            dir,
        )
    }

    #[test]
    fn batches_are_seeded_mixed_and_match_the_stored_data() {
        let (data, dir) = loaded("source", &[Split::Train, Split::Composition]);
        let mut source = DatasetSource::new(&data, Split::Train, Task::Hopper).unwrap();
        assert_eq!((source.num_variants(), source.num_pairs()), (3, 2));
        let a = source.next_batch(9, 16, 4).unwrap();
        let b = source.next_batch(9, 16, 4).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, source.next_batch(10, 16, 4).unwrap());
        assert_eq!((a.batch_size(), a.horizon()), (16, 4));
        assert!(a.statics().len() > 1, "a batch mixes morphologies");
        // Every segment's observations are a window of one stored segment of its variant.
        let obs_dim = a.obs_dim();
        for seg in 0..a.batch_size() {
            let g = &a.statics()[a.segment_graph()[seg]];
            let v = source
                .variants
                .iter()
                .find(|v| &v.data.statics == g)
                .unwrap();
            let rows: Vec<f32> = (0..=4)
                .flat_map(|t| {
                    let s = (t * a.batch_size() + seg) * obs_dim;
                    a.observations()[s..s + obs_dim].to_vec()
                })
                .collect();
            let k = v.data.states();
            let found = (0..v.data.segments).any(|s| {
                (0..=v.data.steps - 4).any(|start| {
                    let from = (s * k + start) * obs_dim;
                    v.data.observations[from..from + 5 * obs_dim]
                        .iter()
                        .zip(&rows)
                        .all(|(x, y)| (*x as f32) == *y)
                })
            });
            assert!(found, "segment {seg} is not a window of its variant's data");
        }
        assert!(
            source.next_batch(1, 4, 7).is_err(),
            "horizon beyond the segment length"
        );
        assert!(DatasetSource::new(&data, Split::Composition, Task::Hopper).is_err());
        let paired = source.next_paired_batch(3, 8).unwrap().unwrap();
        assert_eq!(paired.first.horizon(), tiny_config().paired_segment_length);
        assert_eq!(paired.first.actions(), paired.second.actions());
        // Both sides start at the aligned pose: the same joint state at step 0.
        let joints = paired.first.edge_state().len() / (paired.first.horizon() + 1);
        assert_eq!(
            paired.first.edge_state()[..joints],
            paired.second.edge_state()[..joints]
        );
        assert_ne!(paired.first.statics(), paired.second.statics());
        assert_ne!(paired.first.observations(), paired.second.observations());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn normalizers_ignore_test_splits_and_round_trip() {
        let (data, dir) = loaded("norm", &[Split::Train, Split::Composition]);
        let train_only: Vec<&VariantDataset> = data.split(Split::Train).collect();
        let a = DatasetNormalizers::fit(train_only, Split::Train).unwrap();
        let b = DatasetNormalizers::fit(&data.variants, Split::Train).unwrap();
        assert_eq!(a, b, "composition data changed the training normalizers");
        assert_eq!(a.node.rows, 3 * 3 * 7 * 4);
        assert_eq!(a.observation.features(), 11);
        a.save(&dir).unwrap();
        assert_eq!(DatasetNormalizers::load(&dir, Split::Train).unwrap(), a);
        assert!(DatasetNormalizers::fit(&data.variants, Split::Composition).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
