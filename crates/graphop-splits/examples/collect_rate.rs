//! The dataset pipeline's step rate against graphop-sim's raw parallel collection.
//!
//! For each family, the split set of the given sizes is generated and the datasets of every
//! variant (plus the training pairs) are collected into a fresh directory: MJCF edits,
//! compilation, graph construction, parallel collection, safetensors with checksums, the
//! train-only normalizers. Then graphop-sim's `collect` / `collect_paired` run exactly the
//! same rollouts (recorded seeds and policies) on the already compiled models, on the same
//! rayon pool. Both rates count environment steps; the two alternate for [`ROUNDS`] rounds
//! and the best time of each is reported (the machine may be shared).
//!
//! Run (release): `cargo run --release -p graphop-splits --example collect_rate --
//! [train] [others] [segments] [segment_length] [pairs] [pair_segments]`
//! (defaults 16 8 32 26 8 8: 16 training variants, 8 per other split).

use std::time::Instant;

use graphop_splits::{
    CollectionConfig, DatasetNormalizers, Datasets, FamilyModel, PreparedVariant, Split, SplitSpec,
    SplitTable, generate, paired_jobs, rollout_jobs,
};

/// Measurement rounds per family (pipeline and raw alternate; the best time of each counts).
const ROUNDS: usize = 2;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let arg = |i: usize, default: usize| args.get(i).copied().unwrap_or(default);
    let (train, others) = (arg(0, 16), arg(1, 8));
    let config = CollectionConfig::new(arg(2, 32), arg(3, 26), arg(4, 8), arg(5, 8), 0);
    // `others` per split: interpolation combinations, multi-factor extrapolations, corner tests
    // (the one-factor interpolation/extrapolation variants and the compositions come on top).
    let spec = SplitSpec::new(train, others, 1, others, train, others);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let table = SplitTable::from_path(root.join("data/splits.toml"))?;
    let scratch = std::env::temp_dir().join(format!("graphop-collect-rate-{}", std::process::id()));
    println!(
        "config: {} segments x {} steps per variant, {} pairs x {} paired segments per training split, rayon threads {}",
        config.segments_per_variant,
        config.segment_length,
        config
            .paired_pairs
            .map_or("all".to_string(), |n| n.to_string()),
        config.paired_segments_per_pair,
        rayon::current_num_threads()
    );
    let (mut p_steps, mut p_secs, mut r_steps, mut r_secs) = (0usize, 0.0, 0usize, 0.0);
    for family in ["hopper", "walker2d", "half_cheetah"] {
        let fm = FamilyModel::load(&table, family, root.join("data/models"))?;
        let set = generate(&table, family, &spec, 0)?;
        let pipeline = |round: usize| -> Result<(Datasets, f64), Box<dyn std::error::Error>> {
            let dir = scratch.join(format!("{family}-{round}"));
            let start = Instant::now();
            let data = Datasets::ensure(&dir, &fm, &set, &Split::ALL, &config)?;
            for split in [Split::Train, Split::CornerTrain] {
                DatasetNormalizers::fit(data.split(split), split)?.save(&dir)?;
            }
            let secs = start.elapsed().as_secs_f64();
            assert_eq!(data.reused, 0, "the scratch directory must start empty");
            Ok((data, secs))
        };
        let (data, mut secs) = pipeline(0)?;
        // The same rollouts, raw.
        let task: graphop_sim::Task = family.parse()?;
        let prepared: Vec<PreparedVariant> = set
            .variants
            .iter()
            .map(|v| PreparedVariant::new(&fm, v))
            .collect::<Result<_, _>>()?;
        let by_id = |id: &str| prepared.iter().find(|p| p.info.id == id).expect("prepared");
        let jobs: Vec<_> = data
            .variants
            .iter()
            .flat_map(|d| rollout_jobs(task, by_id(&d.info().id), d))
            .collect();
        let pjobs: Vec<_> = data
            .pairs
            .iter()
            .flat_map(|d| {
                let a = &d.meta.variants[0].id;
                let a_data = data.variants.iter().find(|v| &v.info().id == a);
                let a_data = a_data.expect("a pair's first variant has a dataset");
                paired_jobs(task, (by_id(a), a_data), by_id(&d.meta.variants[1].id), d)
            })
            .collect();
        // Rounds alternate with the pipeline (the machine is shared): best time of each.
        let mut raw_secs = f64::INFINITY;
        let mut raw = 0;
        for round in 0..ROUNDS {
            if round > 0 {
                secs = secs.min(pipeline(round)?.1);
            }
            let start = Instant::now();
            let single = graphop_sim::collect(&jobs);
            let paired = graphop_sim::collect_paired(&pjobs);
            raw_secs = raw_secs.min(start.elapsed().as_secs_f64());
            raw = 0;
            for t in single {
                raw += t?.len();
            }
            for r in paired {
                let (a, b) = r?;
                raw += a.len() + b.len();
            }
        }
        assert_eq!(
            raw, data.simulated_steps,
            "the raw run simulates the same steps"
        );
        println!(
            "{family:>12}: {} variants + {} pairs, {} steps; pipeline {secs:.2} s = {:.0} steps/s; raw {raw_secs:.2} s = {:.0} steps/s; {:.1} %",
            data.variants.len(),
            data.pairs.len(),
            raw,
            raw as f64 / secs,
            raw as f64 / raw_secs,
            100.0 * raw_secs / secs
        );
        p_steps += data.simulated_steps;
        p_secs += secs;
        r_steps += raw;
        r_secs += raw_secs;
    }
    std::fs::remove_dir_all(&scratch)?;
    let (p, r) = (p_steps as f64 / p_secs, r_steps as f64 / r_secs);
    println!(
        "all families: pipeline {p:.0} steps/s, graphop-sim raw {r:.0} steps/s, ratio {:.1} %",
        100.0 * p / r
    );
    Ok(())
}
