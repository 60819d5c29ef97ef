//! Links the system MuJoCo library (Debian's `libmujoco-dev`, version 2.2.2).
//!
//! `MUJOCO_LIB_DIR` names a directory holding `libmujoco.so` when it is not in the linker's
//! default search path. When the library cannot be found the build stops with one line
//! telling to install `libmujoco-dev`.

use std::path::{Path, PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-env-changed=LIBRARY_PATH");

    let explicit = std::env::var_os("MUJOCO_LIB_DIR").map(PathBuf::from);
    if let Some(dir) = &explicit {
        println!("cargo:rustc-link-search=native={}", dir.display());
    }
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        let candidates = search_dirs(explicit.as_deref());
        if !candidates.iter().any(|d| d.join("libmujoco.so").exists()) {
            eprintln!(
                "error: libmujoco.so not found (searched {}): install libmujoco-dev \
                 (apt-get install libmujoco-dev) or set MUJOCO_LIB_DIR",
                candidates
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            std::process::exit(1);
        }
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");
}

/// Directories the linker would search for `libmujoco.so` on a Debian-like system.
fn search_dirs(explicit: Option<&Path>) -> Vec<PathBuf> {
    if let Some(dir) = explicit {
        return vec![dir.to_path_buf()];
    }
    let mut dirs = Vec::new();
    if let Some(paths) = std::env::var_os("LIBRARY_PATH") {
        dirs.extend(std::env::split_paths(&paths));
    }
    let arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let multiarch = match arch.as_str() {
        "x86" => "i386".to_owned(),
        other => other.to_owned(),
    };
    for dir in [
        format!("/usr/lib/{multiarch}-linux-gnu"),
        format!("/lib/{multiarch}-linux-gnu"),
        "/usr/local/lib".to_owned(),
        "/usr/lib64".to_owned(),
        "/usr/lib".to_owned(),
        "/lib".to_owned(),
    ] {
        dirs.push(PathBuf::from(dir));
    }
    dirs
}
