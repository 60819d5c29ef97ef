//! How far the behaviour planner moves a robot: mean forward velocity and healthy share of
//! planner rollouts on a canonical model, for a few budgets.
//!
//! `cargo run --release -p graphop-sim --example planner_sweep -- walker2d 60 4`
//! (family, steps per rollout, rollouts per budget).

use std::sync::Arc;

use graphop_sim::{Env, EnvConfig, LocomotionEnv, Model, PlannerSpec, Task, rollout_with_planner};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let family = args.get(1).map_or("walker2d", String::as_str);
    let steps: usize = args.get(2).map_or(Ok(60), |s| s.parse())?;
    let rollouts: u64 = args.get(3).map_or(Ok(4), |s| s.parse())?;
    let task: Task = family.parse()?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/models");
    let xml = std::fs::read_to_string(root.join(format!("{family}.xml")))?;
    let model = Arc::new(Model::from_xml_str(&xml)?);
    let config = EnvConfig {
        terminate_when_unhealthy: false,
        ..EnvConfig::gymnasium(task)
    };
    println!("samples horizon sigma | forward m/s | healthy share");
    for (samples, horizon, sigma) in [(16, 8, 0.5), (16, 16, 0.5), (32, 16, 0.5), (32, 32, 0.5)] {
        let spec = PlannerSpec {
            samples,
            horizon,
            sigma,
            action_sigma: 0.3,
        };
        let (mut vx, mut healthy, mut states) = (0.0, 0usize, 0usize);
        for seed in 0..rollouts {
            let mut env = LocomotionEnv::new(task, model.clone(), config)?;
            let t = rollout_with_planner(&mut env, seed, spec, steps)?;
            let dt = env.dt();
            vx += (t.qpos_at(t.len())[0] - t.qpos_at(0)[0]) / (t.len() as f64 * dt);
            healthy += t.healthy.iter().filter(|&&h| h).count();
            states += t.healthy.len();
        }
        println!(
            "{samples:>7} {horizon:>7} {sigma:>5} | {:>11.3} | {:.2}",
            vx / rollouts as f64,
            healthy as f64 / states as f64
        );
    }
    Ok(())
}
