//! Relative paths on the command line mean the caller's directory (issue #20), while the
//! defaults (`data/splits.toml`, `data/models`, `results/…`) and profile names still name
//! the checkout.

use std::path::Path;
use std::process::Command;

/// Runs the xtask binary in `cwd` with `args`; returns (success, stdout, stderr).
fn xtask_in(cwd: &Path, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .current_dir(cwd)
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("xtask runs");
    let text = |b: Vec<u8>| String::from_utf8(b).expect("utf-8");
    (out.status.success(), text(out.stdout), text(out.stderr))
}

#[test]
fn a_relative_model_path_is_read_from_the_callers_directory() {
    // xtask/ is inside the checkout: the root is found above it, the path is read from here.
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (ok, stdout, stderr) = xtask_in(here, &["graph", "../data/models/hopper.xml"]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("torso"), "{stdout}");
}

#[test]
fn a_relative_output_directory_is_written_under_the_callers_directory() {
    let tmp = std::env::temp_dir().join(format!("graphop-xtask-paths-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).unwrap();
    }
    std::fs::create_dir_all(&tmp).unwrap();
    // Outside any checkout: the defaults still come from the checkout xtask was built in.
    let args = ["splits", "--family", "hopper", "--write", "variants"];
    let (ok, _, stderr) = xtask_in(&tmp, &args);
    assert!(ok, "{stderr}");
    assert!(tmp.join("variants/manifest.json").is_file(), "{stderr}");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    assert!(!root.join("variants").exists(), "written into the checkout");
    std::fs::remove_dir_all(&tmp).unwrap();
}
