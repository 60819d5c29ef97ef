//! Paths on the command line: a relative path the user types means the directory they typed
//! it in, although xtask runs from the workspace root (so that `data/…` and `results/…`
//! defaults name the checkout).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The working directory xtask was started in, recorded before it moves to the root.
static INVOKED_IN: OnceLock<PathBuf> = OnceLock::new();

/// Records the caller's working directory; call once, before leaving it.
pub fn record_invocation_dir() {
    if let Ok(cwd) = std::env::current_dir() {
        let _ = INVOKED_IN.set(cwd);
    }
}

/// `path` as the caller meant it: unchanged when absolute, else joined to the directory the
/// command was started in (the current directory when none was recorded).
pub fn caller_relative(path: &Path) -> PathBuf {
    if path.is_absolute() {
        return path.to_path_buf();
    }
    match INVOKED_IN.get() {
        Some(dir) => dir.join(path),
        None => path.to_path_buf(),
    }
}

/// clap value parser of every path argument: [`caller_relative`].
pub fn from_caller(arg: &str) -> Result<PathBuf, std::convert::Infallible> {
    Ok(caller_relative(Path::new(arg)))
}

/// A default inside the workspace root (xtask's working directory when clap runs), as an
/// absolute path so that [`from_caller`] leaves it alone.
pub fn in_root(relative: &str) -> PathBuf {
    std::env::current_dir()
        .map(|root| root.join(relative))
        .unwrap_or_else(|_| PathBuf::from(relative))
}

/// A `--profile` argument: a bare name is a shipped profile (`data/profiles/<name>.toml` in
/// the root), anything else a file relative to the caller.
pub fn profile(name_or_path: &str) -> PathBuf {
    let resolved = graphop_bench::profile::resolve(name_or_path);
    if resolved == Path::new(name_or_path) {
        caller_relative(&resolved)
    } else {
        resolved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_paths_and_profile_names_are_left_alone() {
        let abs = std::env::temp_dir().join("x");
        assert_eq!(caller_relative(&abs), abs);
        assert_eq!(profile("smoke"), Path::new("data/profiles/smoke.toml"));
    }
}
