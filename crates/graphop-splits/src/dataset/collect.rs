//! Collection: a variant prepared for MuJoCo, its segments and its paired segments.

use super::*;

pub(super) fn seed_from(parts: &[&[u8]]) -> u64 {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    let d = h.finalize();
    u64::from_le_bytes(d[..8].try_into().expect("8 bytes"))
}

pub(super) fn cache_key(texts: &[&str], config: &CollectionConfig) -> String {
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
        // An appended link is deeper than any canonical body: it keeps the family's type
        // width, typed as the link it copies (a no-op for the family's own topology).
        let statics = StaticGraph::of(&graph)
            .and_then(|g| g.with_types_capped(fm.body_types()))
            .map_err(|e| mismatch(e.to_string()))?;
        Ok(PreparedVariant {
            info: VariantInfo {
                id,
                split: variant.split,
                multipliers: *variant.morphology.multipliers(),
                overrides: variant.morphology.overrides().to_vec(),
                extra_links: variant.morphology.extra_links(),
                mjcf_sha256: sha256_hex(&mjcf),
            },
            mjcf,
            model,
            statics,
        })
    }
}

pub(super) fn meta(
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
    pub(super) fn from_trajectories(trajs: &[Trajectory], statics: StaticGraph) -> SegmentArrays {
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

pub(super) fn segment_seed(
    config: &CollectionConfig,
    shas: &[&str],
    segment: usize,
    attempt: u64,
) -> u64 {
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
pub(super) struct PairOrigin {
    seed: u64,
    segment: usize,
    step: usize,
}

impl PairOrigin {
    /// A start drawn from `seed`: a segment of `a_data`, then a step that leaves
    /// `paired_segment_length` recorded actions.
    pub(super) fn draw(seed: u64, a_data: &VariantDataset) -> PairOrigin {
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
    pub(super) fn job(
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
