//! The simulator reference rows of the benchmark (`graphop_bench::references`) on the smoke
//! profile's Hopper: the variant's own simulator scores 0 from a stored state, the nearest
//! training morphology of a training variant is itself, the blind floor is the mean of the
//! training simulators' predictions (recomputed here independently), and no transferred
//! start sits deeper in the floor than the state it came from.

use std::sync::Arc;

use graphop::bench::csv::Row;
use graphop::bench::pipeline::{self, FamilyData};
use graphop::bench::profile::Profile;
use graphop::bench::{Timings, evaluate, references};
use graphop::sim::{Aligner, Env as _, EnvConfig, LocomotionEnv, Model};
use graphop::splits::{Split, SplitTable};

fn smoke(starts_per_segment: usize) -> (Profile, FamilyData) {
    let mut profile = Profile::load(std::path::Path::new("data/profiles/smoke.toml")).unwrap();
    profile.eval.starts_per_segment = starts_per_segment;
    profile.validate().unwrap();
    let table = SplitTable::from_path("data/splits.toml").unwrap();
    let out = std::env::temp_dir().join(format!("graphop-references-{}", std::process::id()));
    let data = pipeline::prepare_family(&profile, &table, "hopper", &out, &mut Timings::default())
        .unwrap();
    (profile, data)
}

fn values<'a>(rows: &'a [Row], model: &'a str) -> impl Iterator<Item = &'a Row> + 'a {
    rows.iter().filter(move |r| r.model == model)
}

#[test]
fn own_simulator_is_exact_and_nearest_of_a_training_variant_is_itself() {
    let (profile, data) = smoke(1);
    let rows = references::rows(&profile, &data).unwrap();
    let n_variants = data.datasets.variants.len() * profile.eval.horizons.len();
    for name in [
        references::SIM_TRUE,
        references::SIM_BLIND,
        references::SIM_NEAREST,
        references::SIM_CANONICAL,
    ] {
        assert_eq!(
            values(&rows, name).count(),
            n_variants,
            "{name}: one row per variant × H"
        );
    }
    // The simulated steps are the recorded ones bit for bit; only the rounding of
    // o_0 + (o'_h − o'_0) is left (of order 1e-32 in nmse).
    for r in values(&rows, references::SIM_TRUE) {
        assert!(r.value < 1e-24, "sim-true from step-0 stored states: {r:?}");
    }
    for r in values(&rows, references::SIM_NEAREST).filter(|r| r.split == "train") {
        assert!(
            r.value < 1e-24,
            "a training variant is its own nearest: {r:?}"
        );
    }
    // A held-out variant is not a training morphology: the blind floor errs there.
    assert!(
        values(&rows, references::SIM_BLIND)
            .filter(|r| r.split == "extrapolation" && r.horizon == 10)
            .all(|r| r.value > 0.0)
    );
}

#[test]
fn later_starts_stay_within_the_solver_tolerance() {
    let (profile, data) = smoke(3);
    let rows = references::rows(&profile, &data).unwrap();
    for r in values(&rows, references::SIM_TRUE) {
        assert!(
            r.value < 1e-6,
            "sim-true without the stored warm start: {r:?}"
        );
    }
}

/// The blind prediction of one variant computed independently: each training simulator from
/// the aligned start, rolled under the recorded actions, averaged.
fn blind_by_hand(data: &FamilyData, profile: &Profile, variant: usize) -> Vec<f64> {
    let d = &data.datasets.variants[variant];
    let starts = profile.eval_starts(d).unwrap();
    let horizon = profile.max_horizon();
    let compile = |m: &graphop::splits::Morphology| {
        Arc::new(Model::from_xml_str(&data.family_model.variant_mjcf(m).unwrap()).unwrap())
    };
    let own_variant = data
        .set
        .variants
        .iter()
        .find(|v| v.id == d.info().id)
        .unwrap();
    let own = compile(&own_variant.morphology);
    let training: Vec<_> = data.set.split(Split::Train).collect();
    let config = EnvConfig {
        terminate_when_unhealthy: false,
        reset_noise: false,
        max_episode_steps: None,
        features: false,
        contact_forces_in_observation: false,
    };
    let mut mean = vec![0.0; starts.len() * horizon * d.data.obs_dim];
    for t in &training {
        let model = compile(&t.morphology);
        let mut aligner = Aligner::new(own.clone(), model.clone()).unwrap();
        let mut env = LocomotionEnv::new(data.task, model, config).unwrap();
        let mut k = 0;
        for &s in &starts {
            let (qpos, qvel) = evaluate::state(&d.data, s);
            let a = aligner.align(qpos, qvel).unwrap();
            let x0 = env.reset_to_state(&a.qpos, &a.qvel).unwrap().vector;
            let o0 = evaluate::observation(&d.data, s, 0).to_vec();
            for h in 0..horizon {
                let x = env
                    .step(evaluate::action(&d.data, s, h))
                    .unwrap()
                    .observation
                    .vector;
                for i in 0..o0.len() {
                    mean[k] += (o0[i] + x[i] - x0[i]) / training.len() as f64;
                    k += 1;
                }
            }
        }
    }
    mean
}

#[test]
fn the_blind_floor_is_the_mean_of_the_training_simulators() {
    let (profile, data) = smoke(2);
    let rows = references::rows(&profile, &data).unwrap();
    let variant = data
        .datasets
        .variants
        .iter()
        .position(|d| d.info().split == Split::Extrapolation)
        .unwrap();
    let d = &data.datasets.variants[variant];
    let predicted = blind_by_hand(&data, &profile, variant);
    let std = data.normalizers[0].observation.scales();
    let starts = profile.eval_starts(d).unwrap();
    let errors = evaluate::score(
        &predicted,
        d,
        &starts,
        profile.max_horizon(),
        &std,
        &profile.eval.horizons,
    )
    .unwrap();
    for e in errors {
        let row = values(&rows, references::SIM_BLIND)
            .find(|r| r.variant == d.info().id && r.horizon == e.horizon)
            .unwrap();
        let tol = 1e-9 * e.nmse.abs().max(1e-12);
        assert!(
            (row.value - e.nmse).abs() <= tol,
            "H={}: {} vs {}",
            e.horizon,
            row.value,
            e.nmse
        );
    }
}

#[test]
fn no_transferred_start_sits_deeper_in_the_floor() {
    let (profile, data) = smoke(3);
    let compile = |m: &graphop::splits::Morphology| {
        Arc::new(Model::from_xml_str(&data.family_model.variant_mjcf(m).unwrap()).unwrap())
    };
    let training: Vec<_> = data
        .set
        .split(Split::Train)
        .map(|v| compile(&v.morphology))
        .collect();
    let mut checked = 0;
    for d in &data.datasets.variants {
        let v = data
            .set
            .variants
            .iter()
            .find(|v| v.id == d.info().id)
            .unwrap();
        let own = compile(&v.morphology);
        for to in &training {
            let mut aligner = Aligner::new(own.clone(), to.clone()).unwrap();
            for s in profile.eval_starts(d).unwrap() {
                let (qpos, qvel) = evaluate::state(&d.data, s);
                let a = aligner.align(qpos, qvel).unwrap();
                let source = aligner.source_depth(qpos, qvel);
                let target = aligner.target_depth(&a.qpos, &a.qvel);
                assert!(
                    target <= source + 1e-9,
                    "{}: depth {target} > {source}",
                    d.info().id
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "{checked} transfers checked");
}
