//! One writer per output: an exclusive lock file holding the owner's process id.
//!
//! `bench-splits` locks its whole output directory (`<out>/.lock`); a `bench-cell` unit locks
//! only its own unit (beside its part file), so the units of a Slurm array still share one
//! directory, but two runs of the same work fail at once with the holder's PID instead of
//! interleaving their logs and checkpoints. A lock whose process is gone (a killed run) is
//! taken over.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{BenchError, Result, ResultExt as _};

/// A held lock; released (the file removed) when dropped.
#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
}

impl DirLock {
    /// Takes the lock file `path` for `what` (named in the error when another live process
    /// holds it).
    pub fn acquire(path: &Path, what: &str) -> Result<DirLock> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)
            {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id())
                        .with_context(|| format!("writing {}", path.display()))?;
                    return Ok(DirLock {
                        path: path.to_path_buf(),
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    if let Some(pid) = holder(path) {
                        return Err(BenchError::Invalid(format!(
                            "{what} is in use by process {pid} (lock file {}); wait for it to \
                             finish, or remove the file if that process is gone",
                            path.display()
                        )));
                    }
                    // A stale lock (its process is gone, or the file is unreadable): take over.
                    let _ = std::fs::remove_file(path);
                }
                Err(e) => {
                    return Err(e)
                        .with_context(|| format!("cannot create lock {}", path.display()));
                }
            }
        }
        Err(BenchError::Invalid(format!(
            "cannot take the lock {}",
            path.display()
        )))
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The live process holding the lock at `path`, if any.
pub fn holder(path: &Path) -> Option<u32> {
    let pid: u32 = std::fs::read_to_string(path).ok()?.trim().parse().ok()?;
    let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
    alive.then_some(pid)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("graphop-lock-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_second_holder_is_refused_with_the_pid_and_a_released_lock_is_free() {
        let dir = scratch("twice");
        let path = dir.join(".lock");
        let held = DirLock::acquire(&path, "results/x").unwrap();
        let err = DirLock::acquire(&path, "results/x").unwrap_err().chain();
        assert!(
            err.contains(&format!("in use by process {}", std::process::id())),
            "{err}"
        );
        drop(held);
        assert!(!path.exists());
        let _again = DirLock::acquire(&path, "results/x").unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_stale_lock_of_a_dead_process_is_taken_over() {
        let dir = scratch("stale");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(".lock");
        // PIDs are below 2^22 on Linux: this one cannot be alive.
        std::fs::write(&path, "4294967290\n").unwrap();
        assert_eq!(holder(&path), None);
        let _held = DirLock::acquire(&path, "results/x").unwrap();
        assert_eq!(holder(&path), Some(std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
