//! `cargo xtask …`: the benchmark runner and the developer commands of graphop.
//!
//! Every subcommand lives in its own module; this file only parses the command line and
//! dispatches. The working directory is moved to the workspace root first, so relative
//! paths such as `data/models/hopper.xml` mean the same from anywhere in the tree.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

mod bench;
mod export;
mod graph;
mod log;
mod online;
mod paths;
mod perf;
mod rollout;
mod splits;
mod train;

#[derive(Parser)]
#[command(
    name = "cargo xtask",
    about = "graphop developer and benchmark commands"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    log: log::LogArgs,
}

#[derive(Subcommand)]
enum Command {
    /// The benchmark end to end: splits, data, training, evaluation, report (`results/<profile>/`).
    BenchSplits(bench::BenchArgs),
    /// One unit of the benchmark alone (a family x model x seed cell, a family's references,
    /// or its data), into the part files that `report` merges.
    BenchCell(bench::CellArgs),
    /// Regenerate `report.md` and figures of a results directory from its `metrics.csv`.
    Report(bench::ReportArgs),
    /// Print the morphology graph of an MJCF model (nodes, joint and actuator edges).
    Graph(graph::GraphArgs),
    /// Speed measurements (`perf mlp`: the tensor core's MLP step against raw GEMM).
    Perf(perf::PerfArgs),
    /// Replay a CSV of actions on a task and print qpos/qvel/reward per step (gymnasium check).
    Rollout(rollout::RolloutArgs),
    /// The morphology split set of a family: table, `--json` manifest, `--write DIR` models.
    Splits(splits::SplitsArgs),
    /// Export a split's datasets for Python users (D4RL-style `.npz`).
    Export(export::ExportArgs),
    /// One training run of a profile's model on a family's `train` split, checkpointed.
    Train(train::TrainArgs),
    /// TD-MPC2-style online training of GraphOp-WM on a family's training morphologies, then
    /// zero-shot planning on the interpolation split beside a random policy.
    Online(online::OnlineArgs),
}

/// Runs the command; a user error prints its chain of causes only. anyhow's `Debug`
/// (what `main() -> Result` prints) appends the captured backtrace whenever
/// `RUST_BACKTRACE=1` is set — 44 lines for a bad path. Backtraces stay for panics, which
/// are bugs.
fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}", error_report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// `Error: <message>` and its causes, in anyhow's layout without the backtrace.
fn error_report(e: &anyhow::Error) -> String {
    let mut out = format!("Error: {e}");
    let causes: Vec<String> = e.chain().skip(1).map(ToString::to_string).collect();
    if !causes.is_empty() {
        out.push_str("\n\nCaused by:");
        for (i, cause) in causes.iter().enumerate() {
            if causes.len() == 1 {
                out.push_str(&format!("\n    {cause}"));
            } else {
                out.push_str(&format!("\n    {i}: {cause}"));
            }
        }
    }
    out
}

fn run() -> Result<()> {
    paths::record_invocation_dir();
    let root = workspace_root()?;
    std::env::set_current_dir(&root)
        .with_context(|| format!("cannot enter workspace root {}", root.display()))?;
    let cli = Cli::parse();
    log::init(&cli.log)?;
    match cli.command {
        Command::BenchSplits(args) => bench::run(args),
        Command::BenchCell(args) => bench::run_cell(args),
        Command::Report(args) => bench::run_report(args),
        Command::Graph(args) => graph::run(args),
        Command::Perf(args) => perf::run(args),
        Command::Rollout(args) => rollout::run(args),
        Command::Splits(args) => splits::run(args),
        Command::Export(args) => export::run(args),
        Command::Train(args) => train::run(args),
        Command::Online(args) => online::run(args),
    }
}

/// The workspace root: the checkout the command was started in (the nearest directory at or
/// above the working directory holding `xtask/Cargo.toml` and `data/splits.toml`), so that a
/// copy of the binary, or Slurm scripts it writes, act on the checkout the user is in; the
/// checkout it was compiled in when started from elsewhere.
fn workspace_root() -> Result<std::path::PathBuf> {
    let is_root = |d: &std::path::Path| {
        d.join("xtask/Cargo.toml").is_file() && d.join("data/splits.toml").is_file()
    };
    if let Ok(cwd) = std::env::current_dir()
        && let Some(found) = cwd.ancestors().find(|d| is_root(d))
    {
        return Ok(found.to_path_buf());
    }
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .parent()
        .map(std::path::Path::to_path_buf)
        .context("xtask manifest has no parent directory")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regression_user_errors_print_the_chain_without_a_backtrace() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let one = anyhow::Error::new(io).context("cannot read m.xml");
        assert_eq!(
            error_report(&one),
            "Error: cannot read m.xml\n\nCaused by:\n    No such file"
        );
        let two = one.context("cannot build the graph");
        let report = error_report(&two);
        assert_eq!(
            report,
            "Error: cannot build the graph\n\nCaused by:\n    0: cannot read m.xml\n    1: No such file"
        );
        // anyhow's Debug, as `main() -> Result` printed it, matches except for the
        // backtrace it appends when RUST_BACKTRACE=1 is set.
        assert!(format!("Error: {two:?}").starts_with(&report), "{two:?}");
        assert_eq!(error_report(&anyhow::anyhow!("plain")), "Error: plain");
    }
}
