//! What a long run is doing, said on a terminal and in a log alike.
//!
//! A run (one `bench-splits`, one `bench-cell` unit, one online run) declares its training
//! budget with [`begin_run`]; each piece of work in it (a [`Work`]: a cell's training, a cell's
//! evaluation, a family's data collection, …) has a stage, a label, a count
//! done of a total and a unit. The process-wide reporter (set once with [`configure`], like
//! the `tracing` subscriber) shows them one of two ways:
//!
//! - on a terminal, one [`MultiProgress`]: the run's bar and a bar per active piece of work, each
//!   with its rate and time left;
//! - off a terminal (a file, a pipe, a Slurm log), `progress` log lines through `tracing`
//!   at most once per [`ProgressConfig::every`] per piece of work, and one when each ends:
//!   `stage`, `cell`, `done`/`total` `unit`, `per_sec`, its `cell_left` and the run's
//!   `run_left`.
//!
//! A work's rate is its own count since it started over its wall time; the run's time left
//! is the training steps still to do over the run's rate: steps trained so far in this run
//! over the wall time since its first one (so the evaluation and planning between cells are
//! part of the estimate). Steps found done at the start (a resumed or reused run) count as
//! done but not towards the rate.

use std::io::IsTerminal as _;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How progress is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Bars when standard error is a terminal, log lines otherwise.
    Auto,
    /// Bars.
    Bars,
    /// Log lines at a bounded rate.
    Lines,
    /// Nothing (the end-of-work lines still go to `tracing`, whose filter decides).
    Quiet,
}

/// Settings of the process-wide reporter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProgressConfig {
    /// How progress is shown.
    pub mode: Mode,
    /// Off a terminal: at most one progress line per piece of work per this interval.
    pub every: Duration,
}

impl Default for ProgressConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Auto,
            every: Duration::from_secs(30),
        }
    }
}

/// Sets the process-wide reporter; returns `false` (and changes nothing) when it was already
/// set, by an earlier call or by the first progress shown.
pub fn configure(config: ProgressConfig) -> bool {
    REPORTER.set(Reporter::new(config)).is_ok()
}

/// Runs `f` with the bars hidden, so that what it writes to the terminal is not drawn over
/// (a log writer calls it for every line it writes).
pub fn suspend<R>(f: impl FnOnce() -> R) -> R {
    match &reporter().view {
        View::Bars { multi, .. } => multi.suspend(f),
        View::Lines | View::Quiet => f(),
    }
}

/// Starts the account of a run of `steps` training steps in all: the run's bar and its time
/// left count them until the returned guard is dropped (which clears the run's bar).
#[must_use = "the run ends when the guard is dropped"]
pub fn begin_run(steps: u64) -> RunGuard {
    let r = reporter();
    *r.run.lock().expect("progress lock") = RunAccount {
        total: steps,
        ..RunAccount::default()
    };
    if let View::Bars { multi, run } = &r.view {
        let bar = multi.insert(0, ProgressBar::new(steps));
        bar.set_style(run_style());
        *run.lock().expect("progress lock") = Some(bar);
    }
    RunGuard(())
}

/// The run of [`begin_run`]; dropping it clears the run's bar.
pub struct RunGuard(());

impl Drop for RunGuard {
    fn drop(&mut self) {
        if let View::Bars { run, .. } = &reporter().view
            && let Some(bar) = run.lock().expect("progress lock").take()
        {
            bar.finish_and_clear();
        }
    }
}

/// Counts `steps` training steps of the run as found done at its start (a reused run): done,
/// but not towards the run's rate.
pub fn found_done(steps: u64) {
    let r = reporter();
    r.run.lock().expect("progress lock").found(steps, steps);
    r.refresh_run();
}

/// Where a work's count goes besides its own display.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Counts {
    /// The work's units are the run's training steps.
    RunSteps,
    /// The work's units are its own (variants, files, …).
    Own,
}

/// One piece of work of the run, shown while it lasts.
pub struct Work {
    stage: &'static str,
    label: String,
    unit: &'static str,
    counts: Counts,
    total: u64,
    bar: Option<ProgressBar>,
    state: Mutex<WorkState>,
}

struct WorkState {
    start: u64,
    done: u64,
    started: Instant,
    last_line: Instant,
    last_message: Option<Instant>,
}

impl Work {
    /// Work of `total` `unit`s at stage `stage` (`train`, `eval`, `plan`, `data`, …) named
    /// `label`, `done` of them found done already (a resumed training run).
    pub fn start(
        stage: &'static str,
        label: &str,
        unit: &'static str,
        counts: Counts,
        total: u64,
        done: u64,
    ) -> Work {
        let r = reporter();
        if counts == Counts::RunSteps {
            r.run.lock().expect("progress lock").found(done, total);
        }
        let bar = match &r.view {
            View::Bars { multi, .. } => {
                let bar = multi.add(ProgressBar::new(total));
                bar.set_style(work_style());
                bar.set_prefix(format!("{stage} {label}"));
                bar.set_position(done);
                Some(bar)
            }
            View::Lines | View::Quiet => None,
        };
        let now = Instant::now();
        let work = Work {
            stage,
            label: label.to_string(),
            unit,
            counts,
            total,
            bar,
            state: Mutex::new(WorkState {
                start: done,
                done,
                started: now,
                last_line: now,
                last_message: None,
            }),
        };
        r.refresh_run();
        work
    }

    /// Sets the count done to `done` (shown at a bounded rate).
    pub fn set(&self, done: u64) {
        self.advance(|_| done);
    }

    /// Adds one to the count done (for work finished on several threads).
    pub fn inc(&self) {
        self.advance(|done| done + 1);
    }

    /// Moves the count done from `d` to `to(d)`, under the lock, and shows it.
    fn advance(&self, to: impl FnOnce(u64) -> u64) {
        let r = reporter();
        let mut s = self.state.lock().expect("progress lock");
        let done = to(s.done);
        let delta = done.saturating_sub(s.done);
        s.done = done;
        if self.counts == Counts::RunSteps {
            r.run.lock().expect("progress lock").trained(delta);
        }
        let now = Instant::now();
        match (&r.view, &self.bar) {
            (View::Bars { .. }, Some(bar)) => {
                bar.set_position(done);
                if s.last_message.is_none_or(|t| now - t >= BAR_MESSAGE_EVERY) {
                    s.last_message = Some(now);
                    let left = self.left(&s, now).map_or_else(|| "?".into(), clock);
                    bar.set_message(format!("{} {}/s, {left} left", rate(&s, now), self.unit));
                    r.refresh_run();
                }
            }
            (View::Lines, _) if now - s.last_line >= r.every => {
                s.last_line = now;
                self.line(&s, now, r);
            }
            _ => {}
        }
    }

    /// Ends the work: removes its bar, or off a terminal logs its last progress line.
    pub fn finish(self) {
        let r = reporter();
        if self.bar.is_none() {
            let s = self.state.lock().expect("progress lock");
            self.line(&s, Instant::now(), r);
        }
    }

    /// The work's time left at its own rate (`None` before any unit is done).
    fn left(&self, s: &WorkState, now: Instant) -> Option<Duration> {
        let done = s.done.saturating_sub(s.start) as f64;
        let elapsed = (now - s.started).as_secs_f64();
        (done > 0.0).then(|| {
            Duration::from_secs_f64(self.total.saturating_sub(s.done) as f64 * elapsed / done)
        })
    }

    fn line(&self, s: &WorkState, now: Instant, r: &Reporter) {
        let cell_left = self.left(s, now).map_or_else(|| "unknown".into(), clock);
        let run_left = r.run_left(now).map_or_else(|| "unknown".into(), clock);
        tracing::info!(
            target: "progress",
            stage = %self.stage,
            cell = %self.label,
            done = s.done,
            total = self.total,
            unit = %self.unit,
            per_sec = rate(s, now),
            cell_left = %cell_left,
            run_left = %run_left,
        );
    }
}

impl Drop for Work {
    /// Removes the bar, also of work that ends early with an error.
    fn drop(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
            reporter().refresh_run();
        }
    }
}

/// A work's own rate (units per second since it started, one decimal).
fn rate(s: &WorkState, now: Instant) -> f64 {
    let elapsed = (now - s.started).as_secs_f64();
    if elapsed <= 0.0 {
        return 0.0;
    }
    (s.done.saturating_sub(s.start) as f64 / elapsed * 10.0).round() / 10.0
}

/// `42s`, `3m07s`, `2h05m`.
pub fn clock(d: Duration) -> String {
    let s = d.as_secs_f64().round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// How often a bar's rate and time left are recomputed.
const BAR_MESSAGE_EVERY: Duration = Duration::from_millis(250);

fn work_style() -> ProgressStyle {
    ProgressStyle::with_template("{prefix:.bold} [{bar:30}] {pos}/{len} {msg}")
        .expect("valid template")
        .progress_chars("=> ")
}

fn run_style() -> ProgressStyle {
    ProgressStyle::with_template("run [{bar:30}] {pos}/{len} training steps {msg}")
        .expect("valid template")
        .progress_chars("=> ")
}

/// The training steps of the current run.
#[derive(Debug, Default)]
struct RunAccount {
    /// Steps the run trains in all.
    total: u64,
    /// Steps found done at the start of their work (resumed or reused runs).
    found_done: u64,
    /// Steps trained so far by this run.
    trained: u64,
    /// When this run started training its first step.
    first_step: Option<Instant>,
}

impl RunAccount {
    /// Training work starts with `done` of its `total` steps done: the run's clock starts
    /// with its first work that has steps to train.
    fn found(&mut self, done: u64, total: u64) {
        self.found_done += done;
        if done < total && self.first_step.is_none() {
            self.first_step = Some(Instant::now());
        }
    }

    fn trained(&mut self, steps: u64) {
        self.trained += steps;
    }

    fn left(&self, now: Instant) -> Option<Duration> {
        let elapsed = (now - self.first_step?).as_secs_f64();
        let remaining = self.total.saturating_sub(self.found_done + self.trained);
        (self.trained > 0 && elapsed > 0.0)
            .then(|| Duration::from_secs_f64(remaining as f64 * elapsed / self.trained as f64))
    }
}

enum View {
    Bars {
        multi: MultiProgress,
        /// The current run's bar, between [`begin_run`] and the drop of its guard.
        run: Mutex<Option<ProgressBar>>,
    },
    Lines,
    Quiet,
}

struct Reporter {
    view: View,
    every: Duration,
    run: Mutex<RunAccount>,
}

static REPORTER: OnceLock<Reporter> = OnceLock::new();

fn reporter() -> &'static Reporter {
    REPORTER.get_or_init(|| Reporter::new(ProgressConfig::default()))
}

impl Reporter {
    fn new(config: ProgressConfig) -> Reporter {
        let mode = match config.mode {
            Mode::Auto if std::io::stderr().is_terminal() => Mode::Bars,
            Mode::Auto => Mode::Lines,
            m => m,
        };
        let view = match mode {
            Mode::Bars => View::Bars {
                multi: MultiProgress::with_draw_target(ProgressDrawTarget::stderr()),
                run: Mutex::new(None),
            },
            Mode::Quiet => View::Quiet,
            Mode::Lines | Mode::Auto => View::Lines,
        };
        Reporter {
            view,
            every: config.every,
            run: Mutex::new(RunAccount::default()),
        }
    }

    fn run_left(&self, now: Instant) -> Option<Duration> {
        self.run.lock().expect("progress lock").left(now)
    }

    /// Redraws the run's bar from the account.
    fn refresh_run(&self) {
        let View::Bars { run, .. } = &self.view else {
            return;
        };
        let run = run.lock().expect("progress lock");
        let Some(run) = run.as_ref() else {
            return;
        };
        let account = self.run.lock().expect("progress lock");
        run.set_position(account.found_done + account.trained);
        let left = account
            .left(Instant::now())
            .map_or_else(|| "?".into(), clock);
        run.set_message(format!("{left} left"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_reads_seconds_minutes_and_hours() {
        assert_eq!(clock(Duration::from_millis(400)), "0s");
        assert_eq!(clock(Duration::from_secs(59)), "59s");
        assert_eq!(clock(Duration::from_secs(187)), "3m07s");
        assert_eq!(clock(Duration::from_secs(7500)), "2h05m");
    }

    #[test]
    fn the_run_left_counts_steps_found_done_but_not_towards_the_rate() {
        let start = Instant::now();
        let mut run = RunAccount {
            total: 1000,
            found_done: 400,
            ..RunAccount::default()
        };
        assert_eq!(run.left(start), None, "no rate before the first step");
        run.first_step = Some(start);
        run.trained = 100;
        // 100 steps in 10 s; 500 left at 10 steps/s.
        let left = run.left(start + Duration::from_secs(10)).unwrap();
        assert_eq!(left.as_secs(), 50);
    }
}
