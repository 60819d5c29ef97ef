//! `cargo xtask online --family hopper --profile quick [--steps N] [--out DIR]`: TD-MPC2-style
//! online training of GraphOp-WM on a profile's training morphologies of one family (one
//! morphology per episode, drawn uniformly; health termination on), then zero-shot planning on
//! the interpolation split's morphologies in the real simulator with health termination on,
//! next to a uniform-random policy on the same resets.
//!
//! The morphologies are the ones `bench-splits` uses (graphop-splits `generate` with the
//! profile's split spec and seed, each variant's MJCF from `FamilyModel`); the model has the
//! profile's `graphop` sizes. The run checkpoints every `--checkpoint-every` steps under
//! `<out>/` and a killed run restarted with the same command resumes where it stopped (bit
//! for bit). Results: `<out>/eval.json` (per episode and aggregated: mean and IQM return).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use graphop_plan::{
    ActMode, AgentConfig, Checkpointing, Episode, MorphologyEnv, MppiConfig, OnlineAgent,
    OnlineConfig, UniformRandom, run_episodes, run_online_with,
};
use graphop_sim::{EnvConfig, LocomotionEnv, Task};
use graphop_splits::{FamilyModel, PreparedVariant, Split, SplitSet, SplitTable, generate, iqm};
use graphop_wm::GraphOpWm;
use graphop_wm::trainer::TrainConfig;
use serde::Serialize;

use graphop_bench::profile::{ModelKind, Profile};
use graphop_bench::progress::{self, Counts, Work};

/// Arguments of `cargo xtask online`.
#[derive(clap::Args, Debug)]
pub struct OnlineArgs {
    /// Family to train on (one of the profile's families).
    #[arg(long, default_value = "hopper")]
    family: String,
    /// Profile name (`smoke`, `quick`, `paper`) or a path to a TOML file: its split set and
    /// its `graphop` model sizes are used.
    #[arg(long, default_value = "quick")]
    profile: String,
    /// Environment steps of online training.
    #[arg(long, default_value_t = 12_000)]
    steps: usize,
    /// Steps of uniform random actions before planning (then as many updates in a row).
    #[arg(long, default_value_t = 1_000)]
    seed_steps: usize,
    /// Gradient updates per environment step after the seed steps.
    #[arg(long, default_value_t = 1)]
    updates_per_step: usize,
    /// Segments per update.
    #[arg(long, default_value_t = 64)]
    batch_size: usize,
    /// Checkpoint every this many environment steps.
    #[arg(long, default_value_t = 1_000)]
    checkpoint_every: usize,
    /// Evaluation episodes per interpolation morphology (agent and random policy alike).
    #[arg(long, default_value_t = 5)]
    episodes: usize,
    /// At most this many interpolation morphologies are evaluated (evenly spaced); 0: all.
    #[arg(long, default_value_t = 6)]
    eval_variants: usize,
    /// Episode length cap of the evaluation (gymnasium's 1000 at most).
    #[arg(long, default_value_t = 1000)]
    max_steps: usize,
    /// Also evaluate the known-reward diagnostic (candidates scored with the task's reward
    /// on the decoded observation instead of the reward head).
    #[arg(long)]
    known_reward: bool,
    /// Seed of the run (model initialization, episodes, planner, evaluation resets).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory (default `results/<profile>/online/<family>-seed<seed>`).
    #[arg(long, value_parser = crate::paths::from_caller)]
    out: Option<PathBuf>,
}

/// The planner of the online agent: TD-MPC2's MPPI at a budget that trains online on two
/// cores (TD-MPC2: 6 iterations of 512 samples, 64 elites, 24 policy trajectories).
fn planner() -> MppiConfig {
    MppiConfig {
        horizon: 3,
        iterations: 3,
        samples: 192,
        elites: 32,
        policy_samples: 16,
        temperature: 0.5,
        min_std: 0.05,
        max_std: 2.0,
        discount: 0.99,
    }
}

/// One evaluated morphology.
#[derive(Serialize)]
struct VariantResult {
    id: String,
    agent: Vec<Episode>,
    random: Vec<Episode>,
    #[serde(skip_serializing_if = "Option::is_none")]
    known_reward: Option<Vec<Episode>>,
}

/// Mean and IQM of the returns of a set of episodes.
#[derive(Serialize)]
struct Aggregate {
    episodes: usize,
    mean_return: f64,
    iqm_return: f64,
    mean_length: f64,
}

#[allow(clippy::cast_precision_loss)] // episode counts
fn aggregate(episodes: &[&Episode]) -> Result<Aggregate> {
    let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
    let n = returns.len() as f64;
    Ok(Aggregate {
        episodes: returns.len(),
        mean_return: returns.iter().sum::<f64>() / n,
        iqm_return: iqm(&returns)?,
        mean_length: episodes.iter().map(|e| e.length as f64).sum::<f64>() / n,
    })
}

#[derive(Serialize)]
struct Training {
    steps: usize,
    seed_steps: usize,
    updates: usize,
    episodes: usize,
    resumed_at: usize,
    /// Mean return of the last 20 training episodes (with exploration noise).
    last_episodes_mean_return: f64,
    wall_seconds: f64,
}

#[derive(Serialize)]
struct Report {
    family: String,
    profile: String,
    seed: u64,
    train_morphologies: Vec<String>,
    mppi: MppiConfig,
    model_parameters: usize,
    training: Training,
    eval_split: String,
    agent: Aggregate,
    random: Aggregate,
    #[serde(skip_serializing_if = "Option::is_none")]
    known_reward: Option<Aggregate>,
    eval_wall_seconds: f64,
    variants: Vec<VariantResult>,
}

/// The environments of `split`'s variants (at most `max`, evenly spaced; 0: all), with ids.
fn environments(
    fm: &FamilyModel,
    set: &SplitSet,
    split: Split,
    task: Task,
    max: usize,
) -> Result<Vec<(String, MorphologyEnv)>> {
    let members: Vec<_> = set.split(split).collect();
    let picked: Vec<_> = if max == 0 || members.len() <= max {
        members
    } else {
        (0..max).map(|i| members[i * members.len() / max]).collect()
    };
    picked
        .into_iter()
        .map(|v| {
            let p = PreparedVariant::new(fm, v)
                .with_context(|| format!("preparing variant {}", v.id))?;
            let env = LocomotionEnv::new(task, p.model, EnvConfig::gymnasium(task))?;
            Ok((v.id.clone(), MorphologyEnv::new(env, p.statics)?))
        })
        .collect()
}

/// GraphOp-WM with the profile's `graphop` sizes for graphs with `body_types` body types of
/// a family of `task`.
fn model(profile: &Profile, body_types: usize, task: Task, seed: u64) -> Result<GraphOpWm> {
    let spec = profile
        .models
        .iter()
        .find(|m| m.kind == ModelKind::Graphop && m.ablation == Default::default())
        .with_context(|| format!("the profile `{}` has no graphop model", profile.name))?;
    Ok(GraphOpWm::new(spec.wm_config(body_types, task)?, seed)?)
}

/// What a run trains on and where it writes: the profile, the family's split set and
/// model, the training morphologies and the output directory.
struct Setup {
    profile: Profile,
    task: Task,
    out: PathBuf,
    set: SplitSet,
    fm: FamilyModel,
    train_ids: Vec<String>,
    train_envs: Vec<MorphologyEnv>,
}

/// Loads the profile and the family's splits, checks the arguments and builds the training
/// environments.
fn setup(args: &OnlineArgs) -> Result<Setup> {
    let profile = Profile::load(&crate::paths::profile(&args.profile))?;
    if !profile.families.contains(&args.family) {
        bail!(
            "--family {}: the profile `{}` has families {:?}",
            args.family,
            profile.name,
            profile.families
        );
    }
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let task: Task = args.family.parse()?;
    let out = args.out.clone().unwrap_or_else(|| {
        Path::new("results")
            .join(&profile.name)
            .join("online")
            .join(format!("{}-seed{}", args.family, args.seed))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let table = SplitTable::from_path("data/splits.toml")?;
    let set = generate(&table, &args.family, &profile.splits, profile.split_seed)
        .with_context(|| format!("generating the splits of {}", args.family))?;
    let fm = FamilyModel::load(&table, &args.family, "data/models")?;
    let (train_ids, train_envs) = environments(&fm, &set, Split::Train, task, 0)?
        .into_iter()
        .unzip();
    Ok(Setup {
        profile,
        task,
        out,
        set,
        fm,
        train_ids,
        train_envs,
    })
}

/// The online agent over GraphOp-WM with the profile's sizes, checkpointing under `out`,
/// and the model's parameter count.
fn agent(args: &OnlineArgs, s: &Setup) -> Result<(OnlineAgent, usize)> {
    let statics: Vec<_> = s.train_envs.iter().map(|e| e.statics().clone()).collect();
    let body_types = statics[0].topology().num_types();
    let wm = model(&s.profile, body_types, s.task, args.seed)?;
    let parameters = graphop_wm::WorldModel::num_parameters(&wm);
    let config = AgentConfig {
        mppi: planner(),
        train: TrainConfig {
            batch_size: args.batch_size,
            paired_batch_size: 0,
            horizon: 3,
            lr: s.profile.train.lr,
            seed: args.seed,
            ..TrainConfig::default()
        },
    };
    let obs_dim = graphop_sim::Env::observation_dim(&s.train_envs[0]);
    let agent = OnlineAgent::new(wm, statics, obs_dim, config, &s.out.join("model"))?;
    Ok((agent, parameters))
}

/// The training loop with progress lines (resumes from the last checkpoint).
fn train(args: &OnlineArgs, s: &mut Setup, agent: &mut OnlineAgent) -> Result<Training> {
    let online = OnlineConfig {
        total_steps: args.steps,
        seed_steps: args.seed_steps,
        updates_per_step: args.updates_per_step,
        buffer_capacity: args.steps.min(1_000_000),
        seed: args.seed,
        checkpoint: Some(Checkpointing {
            dir: s.out.join("loop"),
            every: args.checkpoint_every,
        }),
    };
    let label = format!("{}/seed-{}", args.family, args.seed);
    let total = args.steps as u64;
    let mut work: Option<Work> = None;
    let t0 = Instant::now();
    let (report, _buffer) = run_online_with(&mut s.train_envs, agent, &online, |done, _| {
        let done = done as u64;
        match &work {
            Some(w) => w.set(done),
            None => {
                if done >= total {
                    tracing::info!(label, steps = done, "online training reused (finished run)");
                } else if done > 0 {
                    tracing::info!(label, "online training resumed from step {done}");
                }
                let w = Work::start("online", &label, "steps", Counts::RunSteps, total, done);
                work = Some(w);
            }
        }
    })?;
    if let Some(w) = work {
        w.finish();
    }
    let recent: Vec<f64> = report.episodes.iter().rev().take(20).map(|e| e.1).collect();
    #[allow(clippy::cast_precision_loss)]
    let recent_mean = recent.iter().sum::<f64>() / recent.len().max(1) as f64;
    Ok(Training {
        steps: args.steps,
        seed_steps: args.seed_steps,
        updates: report.updates,
        episodes: report.episodes.len(),
        resumed_at: report.resumed_at,
        last_episodes_mean_return: recent_mean,
        wall_seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Zero-shot episodes on the interpolation split: the agent, the random policy on the same
/// resets, and the agent with the known reward when asked.
fn evaluate(args: &OnlineArgs, s: &Setup, agent: &mut OnlineAgent) -> Result<Vec<VariantResult>> {
    agent.set_mode(ActMode::Eval);
    let eval_envs = environments(
        &s.fm,
        &s.set,
        Split::Interpolation,
        s.task,
        args.eval_variants,
    )?;
    let label = format!("{}/seed-{}", args.family, args.seed);
    let n = eval_envs.len() as u64;
    let eval_work = Work::start("eval", &label, "variants", Counts::Own, n, 0);
    let mut variants = Vec::new();
    for (i, (id, mut env)) in eval_envs.into_iter().enumerate() {
        let seeds: Vec<u64> = (0..args.episodes as u64)
            .map(|e| graphop_wm::trainer::step_seed(args.seed, (i as u64) << 32 | e, 31))
            .collect();
        let plan_seed = graphop_wm::trainer::step_seed(args.seed, i as u64, 37);
        agent.set_known_reward(false);
        agent.reseed_planner(plan_seed);
        let planned = run_episodes(&mut env, agent, &seeds, args.max_steps)?;
        let mut random_policy = UniformRandom::new(args.seed ^ 0x5eed);
        let random = run_episodes(&mut env, &mut random_policy, &seeds, args.max_steps)?;
        let known_reward = if args.known_reward {
            agent.set_known_reward(true);
            agent.reseed_planner(plan_seed);
            let k = run_episodes(&mut env, agent, &seeds, args.max_steps)?;
            agent.set_known_reward(false);
            Some(k)
        } else {
            None
        };
        eval_work.inc();
        variants.push(VariantResult {
            id,
            agent: planned,
            random,
            known_reward,
        });
    }
    eval_work.finish();
    Ok(variants)
}

/// Prints the evaluation's aggregates.
fn print_result(result: &Report, episodes: usize, path: &Path) {
    println!(
        "interpolation ({} morphologies x {episodes} episodes, health termination on):",
        result.variants.len()
    );
    let line = |name: &str, a: &Aggregate| {
        println!(
            "  {name:<14} mean return {:8.1}  IQM {:8.1}  mean length {:6.1}",
            a.mean_return, a.iqm_return, a.mean_length
        );
    };
    line("agent (MPPI)", &result.agent);
    line("random", &result.random);
    if let Some(k) = &result.known_reward {
        line("known reward", k);
    }
    println!(
        "agent / random mean return: {:.2}x; written {}",
        result.agent.mean_return / result.random.mean_return,
        path.display()
    );
}

/// Runs `cargo xtask online`: setup, training (resumable), evaluation, `eval.json`.
pub fn run(args: OnlineArgs) -> Result<()> {
    let mut s = setup(&args)?;
    let (mut agent, parameters) = agent(&args, &s)?;
    println!(
        "online {}: {} training morphologies, GraphOp-WM of {parameters} parameters, {} steps \
         ({} seed steps), checkpoints under {}",
        args.family,
        s.train_envs.len(),
        args.steps,
        args.seed_steps,
        s.out.display()
    );
    let run = progress::begin_run(args.steps as u64);
    let training = train(&args, &mut s, &mut agent)?;
    let what = if training.resumed_at >= args.steps {
        "reused (a finished run)"
    } else {
        "trained"
    };
    println!(
        "{what}: {} episodes, {} updates in {:.0} s (resumed at step {}), last-20 training \
         return {:.1}",
        training.episodes,
        training.updates,
        training.wall_seconds,
        training.resumed_at,
        training.last_episodes_mean_return
    );
    let t1 = Instant::now();
    let variants = evaluate(&args, &s, &mut agent)?;
    drop(run);
    let all = |f: fn(&VariantResult) -> Option<&Vec<Episode>>| -> Vec<&Episode> {
        variants.iter().filter_map(f).flatten().collect()
    };
    let known_eps = all(|v| v.known_reward.as_ref());
    let result = Report {
        family: args.family.clone(),
        profile: s.profile.name.clone(),
        seed: args.seed,
        train_morphologies: s.train_ids.clone(),
        mppi: planner(),
        model_parameters: parameters,
        training,
        eval_split: Split::Interpolation.to_string(),
        agent: aggregate(&all(|v| Some(&v.agent)))?,
        random: aggregate(&all(|v| Some(&v.random)))?,
        known_reward: if known_eps.is_empty() {
            None
        } else {
            Some(aggregate(&known_eps)?)
        },
        eval_wall_seconds: t1.elapsed().as_secs_f64(),
        variants,
    };
    let path = s.out.join("eval.json");
    let text = serde_json::to_string_pretty(&result)? + "\n";
    graphop_splits::write_atomic(&path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    print_result(&result, args.episodes, &path);
    Ok(())
}
