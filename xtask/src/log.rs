//! What every command says while it runs: `tracing` log lines on standard error (text or
//! one JSON object per line) and the progress of long runs ([`graphop_bench::progress`]),
//! set up once from the global flags `--quiet`, `--log-format` and `--progress-every`.

use std::io::{IsTerminal as _, Write};
use std::time::Duration;

use anyhow::{Result, bail};
use graphop_bench::progress::{self, Mode, ProgressConfig};

/// The log format.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// One readable line per event (progress bars on a terminal).
    Text,
    /// One JSON object per line (progress as lines, never bars), for cluster tooling.
    Json,
}

/// The global flags of the log.
#[derive(clap::Args, Clone, Debug)]
pub struct LogArgs {
    /// Only warnings and errors, no progress (`RUST_LOG` is then ignored).
    #[arg(long, global = true)]
    pub quiet: bool,
    /// How log lines are written on standard error.
    #[arg(long, global = true, value_enum, default_value_t = Format::Text)]
    pub log_format: Format,
    /// Off a terminal (or with `--log-format json`): seconds between two progress lines of
    /// one piece of work (each also gets one when it ends).
    #[arg(long, global = true, default_value_t = 30.0, value_name = "SECONDS")]
    pub progress_every: f64,
}

/// Installs the `tracing` subscriber (`RUST_LOG` filters; default `info`) and the progress
/// reporter.
pub fn init(args: &LogArgs) -> Result<()> {
    if !(args.progress_every.is_finite() && args.progress_every > 0.0) {
        bail!(
            "--progress-every {}: must be a positive number of seconds",
            args.progress_every
        );
    }
    let mode = match (args.quiet, args.log_format) {
        (true, _) => Mode::Quiet,
        (false, Format::Json) => Mode::Lines,
        (false, Format::Text) => Mode::Auto,
    };
    progress::configure(ProgressConfig {
        mode,
        every: Duration::from_secs_f64(args.progress_every),
    });
    let filter = if args.quiet {
        tracing_subscriber::EnvFilter::new("warn")
    } else {
        tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"))
    };
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| BesideBars);
    // Already set only when a test calls this twice in one process: the first one stays.
    let _ = match args.log_format {
        Format::Text => builder
            .with_ansi(std::io::stderr().is_terminal())
            .try_init(),
        Format::Json => builder.json().try_init(),
    };
    Ok(())
}

/// Standard error, written with the progress bars hidden so that no line is drawn over.
struct BesideBars;

impl Write for BesideBars {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        progress::suspend(|| std::io::stderr().write(buf))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}
