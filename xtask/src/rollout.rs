//! `cargo xtask rollout`: replay a CSV of actions on a task and print the trajectory, for
//! checking our environments against gymnasium.
//!
//! Each CSV row is one environment step's normalized action (one column per actuator,
//! comma-separated; blank lines and lines starting with `#` are skipped). The episode starts
//! from the task's reset (with `--no-reset-noise`: exactly qpos0 and zero velocity, which is
//! gymnasium's state after `reset` with the noise scale set to 0). Every row is stepped: the
//! health rule never stops the replay, `terminated` reports gymnasium's value for the step
//! (true when the new state is unhealthy), and there is no time limit.

use anyhow::{Context, Result, bail};
use graphop_sim::{Env, EnvConfig, LocomotionEnv, RootKind, Task};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `cargo xtask rollout`.
#[derive(clap::Args, Debug)]
pub struct RolloutArgs {
    /// MJCF model file (e.g. data/models/hopper.xml, or any morphology variant).
    #[arg(long, value_parser = crate::paths::from_caller)]
    model: PathBuf,
    /// Task whose rules apply: hopper, walker2d, half_cheetah, swimmer or ant.
    #[arg(long)]
    task: Task,
    /// CSV file with one row of actions per environment step.
    #[arg(long, value_parser = crate::paths::from_caller)]
    actions: PathBuf,
    /// Start exactly at qpos0 with zero velocity.
    #[arg(long)]
    no_reset_noise: bool,
    /// Seed of the reset noise (ignored with --no-reset-noise).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object per step: {"t","qpos","qvel","reward","terminated"}.
    #[arg(long)]
    json: bool,
}

/// One printed step.
#[derive(Serialize)]
struct StepLine<'a> {
    t: usize,
    qpos: &'a [f64],
    qvel: &'a [f64],
    reward: f64,
    terminated: bool,
}

/// Parses the action CSV: `columns` numbers per row; errors name the file, line and column.
/// A UTF-8 byte-order mark at the start (as spreadsheet programs write) is skipped.
fn parse_actions(text: &str, columns: usize, source: &str) -> Result<Vec<Vec<f64>>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut rows = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let line_no = index + 1;
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = trimmed.split(',').map(str::trim).collect();
        if fields.len() != columns {
            bail!(
                "{source}: row at line {line_no} has {} columns, the task's model has {columns} actuators",
                fields.len()
            );
        }
        let row = fields
            .iter()
            .enumerate()
            .map(|(col, field)| {
                let value: f64 = field.parse().map_err(|_| {
                    anyhow::anyhow!(
                        "{source}: row at line {line_no}, column {}: {field:?} is not a number",
                        col + 1
                    )
                })?;
                if !value.is_finite() {
                    bail!(
                        "{source}: row at line {line_no}, column {}: {field:?} is not finite",
                        col + 1
                    );
                }
                Ok(value)
            })
            .collect::<Result<Vec<f64>>>()?;
        rows.push(row);
    }
    if rows.is_empty() {
        bail!("{source}: no action rows");
    }
    Ok(rows)
}

/// Reads a text file, refusing at once anything but a regular file (a FIFO would block).
fn read_regular(path: &std::path::Path) -> Result<String> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        bail!("not a regular file (a directory, FIFO, socket or device)");
    }
    Ok(std::fs::read_to_string(path)?)
}

/// The coordinate printed beside x: the height `qpos[1]` of the planar xz robots, `y =
/// qpos[1]` of the Swimmer, the height `qpos[2]` of a free root.
fn second_coordinate(root: RootKind) -> (&'static str, usize) {
    match root {
        RootKind::PlanarXz => ("z", 1),
        RootKind::PlanarXy => ("y", 1),
        RootKind::Free => ("z", 2),
    }
}

/// Runs the command.
pub fn run(args: RolloutArgs) -> Result<()> {
    let mjcf = read_regular(&args.model)
        .with_context(|| format!("cannot read model {}", args.model.display()))?;
    let config = EnvConfig {
        terminate_when_unhealthy: false,
        reset_noise: !args.no_reset_noise,
        max_episode_steps: None,
        features: false,
        // gymnasium's default observation, for the bit-exact comparison.
        contact_forces_in_observation: true,
    };
    let mut env = LocomotionEnv::from_mjcf(args.task, &mjcf, config)
        .with_context(|| format!("cannot load {} as {}", args.model.display(), args.task))?;
    let csv = read_regular(&args.actions)
        .with_context(|| format!("cannot read actions {}", args.actions.display()))?;
    let rows = parse_actions(&csv, env.action_dim(), &args.actions.display().to_string())?;

    env.reset(args.seed);
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for (t, action) in rows.iter().enumerate() {
        let step = env
            .step(action)
            .with_context(|| format!("step {t} (action row {})", t + 1))?;
        let terminated = env.spec().terminated(step.healthy, true);
        let (qpos, qvel) = (env.data().qpos(), env.data().qvel());
        // A diverged step may carry an overflowed reward: it is reported by the error
        // below, never printed as JSON `null` or `inf`.
        let printable = std::iter::once(&step.reward)
            .chain(qpos)
            .chain(qvel)
            .all(|v| v.is_finite());
        if !printable {
        } else if args.json {
            let line = StepLine {
                t,
                qpos,
                qvel,
                reward: step.reward,
                terminated,
            };
            serde_json::to_writer(&mut out, &line)?;
            writeln!(out)?;
        } else {
            let (label, index) = second_coordinate(env.spec().root);
            writeln!(
                out,
                "t={t} x={:.6} {label}={:.6} reward={:.9} terminated={terminated}",
                qpos[0], qpos[index], step.reward
            )?;
        }
        if step.diverged {
            out.flush()?;
            bail!(
                "the simulation diverged at step {t} (reward {}, MuJoCo warnings {:?})",
                step.reward,
                step.warnings.fired().collect::<Vec<_>>()
            );
        }
    }
    out.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_height_is_the_roots_own() {
        // Ant's height is qpos[2] (qpos[1] is its y); Swimmer has none, so y is printed.
        assert_eq!(second_coordinate(Task::Ant.spec().root), ("z", 2));
        assert_eq!(second_coordinate(Task::Swimmer.spec().root), ("y", 1));
        assert_eq!(second_coordinate(Task::Hopper.spec().root), ("z", 1));
    }

    #[test]
    fn parses_rows_skipping_blank_and_comment_lines() {
        let rows = parse_actions("# a\n0.5, -1,1e-3\n\n0,0,0\n", 3, "a.csv").unwrap();
        assert_eq!(rows, vec![vec![0.5, -1.0, 1e-3], vec![0.0, 0.0, 0.0]]);
    }

    #[test]
    fn regression_a_utf8_bom_is_accepted() {
        // It was rejected: `"\u{feff}0" is not a number`.
        let rows = parse_actions("\u{feff}0.5,0,0\n", 3, "a.csv").unwrap();
        assert_eq!(rows, vec![vec![0.5, 0.0, 0.0]]);
        assert!(parse_actions("0,\u{feff}0,0\n", 3, "a.csv").is_err());
    }

    #[test]
    fn wrong_column_count_names_the_row() {
        let err = parse_actions("0,0,0\n0,0\n", 3, "a.csv")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2") && err.contains("2 columns"), "{err}");
    }

    #[test]
    fn non_numbers_name_row_and_column() {
        let err = parse_actions("0,0,0\n0,x,0\n", 3, "a.csv")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("line 2, column 2") && err.contains("\"x\""),
            "{err}"
        );
        let err = parse_actions("nan,0,0\n", 3, "a.csv")
            .unwrap_err()
            .to_string();
        assert!(err.contains("not finite"), "{err}");
        assert!(parse_actions("\n# only comments\n", 3, "a.csv").is_err());
    }
}
