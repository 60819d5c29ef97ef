//! The one thread-count knob: `GRAPHOP_THREADS` (default: all cores) sizes rayon's global
//! pool, through which faer parallelizes when a workspace asks for `Par::Rayon`.

use crate::error::{Result, TensorError};

/// Name of the environment variable.
pub const THREADS_ENV: &str = "GRAPHOP_THREADS";

/// Parses a thread count (a positive integer).
pub fn parse_threads(value: &str) -> Result<usize> {
    match value.trim().parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(TensorError::Threads(format!(
            "{THREADS_ENV}={value:?} is not a positive integer"
        ))),
    }
}

/// The thread count from `GRAPHOP_THREADS`, or the number of available cores when unset.
pub fn threads_from_env() -> Result<usize> {
    match std::env::var(THREADS_ENV) {
        Ok(v) => parse_threads(&v),
        Err(std::env::VarError::NotPresent) => {
            Ok(std::thread::available_parallelism().map_or(1, |n| n.get()))
        }
        Err(e) => Err(TensorError::Threads(format!("{THREADS_ENV}: {e}"))),
    }
}

/// Builds rayon's global pool with `n` threads. If the pool already exists with another
/// size, that is an error (rayon's pool cannot be resized).
pub fn init_thread_pool(n: usize) -> Result<()> {
    if n == 0 {
        return Err(TensorError::Threads("thread count must be positive".into()));
    }
    match rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
    {
        Ok(()) => Ok(()),
        Err(_) if rayon::current_num_threads() == n => Ok(()),
        Err(e) => Err(TensorError::Threads(format!(
            "cannot size the global pool to {n} threads (it already has {}): {e}",
            rayon::current_num_threads()
        ))),
    }
}

/// [`init_thread_pool`] with [`threads_from_env`]; returns the thread count.
pub fn init_threads_from_env() -> Result<usize> {
    let n = threads_from_env()?;
    init_thread_pool(n)?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_positive_counts_only() {
        assert_eq!(parse_threads("2").unwrap(), 2);
        assert_eq!(parse_threads(" 8 ").unwrap(), 8);
        let err = parse_threads("0").unwrap_err();
        assert_eq!(
            err.to_string(),
            "threads: GRAPHOP_THREADS=\"0\" is not a positive integer"
        );
        assert!(parse_threads("all").is_err());
    }
}
