//! Records the commit this crate is built from, so that a run's manifest names the code that
//! computed it rather than whatever the checkout holds when the manifest is written.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let revision = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    // Tracked files edited but not committed: the build is not exactly `revision`.
    let dirty =
        git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let suffix = if dirty { "-dirty" } else { "" };
    println!("cargo:rustc-env=GRAPHOP_BUILD_REVISION={revision}{suffix}");
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
        println!("cargo:rerun-if-changed={dir}/logs/HEAD");
        println!("cargo:rerun-if-changed={dir}/index");
    }
    for tree in [
        "../../crates",
        "../../xtask",
        "../../Cargo.toml",
        "../../data",
    ] {
        println!("cargo:rerun-if-changed={tree}");
    }
}
