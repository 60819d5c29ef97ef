//! The cache: dataset files by content hash, reused when they match, else regenerated.

use super::*;

/// The file of a variant's dataset in a cache directory.
pub(super) fn variant_path(dir: &Path, id: &str) -> PathBuf {
    dir.join(format!("{id}.safetensors"))
}

/// The file of a pair's dataset in a cache directory.
fn pair_path(dir: &Path, a: &str, b: &str) -> PathBuf {
    dir.join(format!("pair_{a}_{b}.safetensors"))
}

/// Why a cached file cannot be used, or `None` when it can.
pub(super) fn unusable<T>(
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
fn ensure_variant(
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
fn ensure_pair(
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
pub(super) fn plan_pairs(count: usize, config: &CollectionConfig) -> Vec<(usize, usize)> {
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
    pub(super) fn tallied(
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
pub(super) fn pair_jobs<'a>(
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
