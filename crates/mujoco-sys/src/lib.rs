//! Raw bindings to Debian's MuJoCo 2.2.2 C library (`libmujoco-dev`).
//!
//! `src/bindings.rs` is generated once by bindgen from the system headers and committed, so
//! building this crate needs no libclang. Only the physics API is bound: `mj_*` / `mju_*`
//! functions and the `mj*` types, variables and constants of `mujoco.h`, `mjmodel.h`,
//! `mjdata.h` and `mjtnum.h`; rendering, UI and visualization (`mjr_*`, `mjui_*`, `mjv_*`) are
//! left out. C enums are plain integer constants with their C names (`mjWARN_BADQACC`, …),
//! because C may store values outside a Rust enum's range. Struct layouts are checked at
//! compile time against the sizes clang computed (`mjModel` 3,280 bytes, `mjData` 41,176,
//! `mjVFS` 2,024,008).
//!
//! Regenerate (needs `libclang-dev`) from the repository root with
//! `cargo run --manifest-path tools/mujoco-bindgen/Cargo.toml`; the tests of this crate
//! compare [`HEADER_SHA256`] with the installed headers, so a changed system MuJoCo is caught
//! without libclang.
//!
//! Everything here is `unsafe` raw FFI; the safe layer is `graphop-sim`. Note that the
//! library must be checked with `mj_version() == mjVERSION_HEADER` before use: bindings
//! against another library version read the wrong struct fields silently.

#![allow(
    non_upper_case_globals,
    non_camel_case_types,
    non_snake_case,
    missing_docs,
    clippy::all,
    clippy::pedantic,
    rustdoc::all
)]

include!("bindings.rs");

#[cfg(test)]
mod tests {
    use super::*;
    use sha2::{Digest, Sha256};
    use std::path::PathBuf;

    /// Directory holding the installed MuJoCo headers (`MUJOCO_INCLUDE_DIR` overrides the
    /// Debian location).
    fn header_dir() -> PathBuf {
        std::env::var_os("MUJOCO_INCLUDE_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from("/usr/include/mujoco"))
    }

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn committed_bindings_match_installed_headers() {
        let dir = header_dir();
        for (name, expected) in HEADER_SHA256 {
            let path = dir.join(name);
            let bytes = std::fs::read(&path).unwrap_or_else(|e| {
                panic!(
                    "cannot read {} ({e}): install libmujoco-dev or set MUJOCO_INCLUDE_DIR",
                    path.display()
                )
            });
            let actual = hex(&Sha256::digest(&bytes));
            assert_eq!(
                actual,
                expected,
                "{} changed since src/bindings.rs was generated: regenerate with \
                 `cargo run --manifest-path tools/mujoco-bindgen/Cargo.toml`",
                path.display()
            );
        }
    }

    #[test]
    fn linked_library_is_the_bound_version() {
        // SAFETY: mj_version takes no arguments and only returns a compile-time constant of
        // the library.
        let version = unsafe { mj_version() };
        assert_eq!(version, mjVERSION_HEADER as i32);
    }

    #[test]
    fn struct_sizes_match_the_c_layout() {
        // bindgen's layout checks already run at compile time; these are the sizes from the
        // 2.2.2 headers as gcc compiles them (`sizeof` in a C program), an independent check.
        assert_eq!(std::mem::size_of::<mjModel>(), 3280);
        assert_eq!(std::mem::size_of::<mjData>(), 41176);
        assert_eq!(std::mem::size_of::<mjVFS>(), 2_024_008);
        assert_eq!(std::mem::size_of::<mjContact>(), 528);
        assert_eq!(std::mem::size_of::<mjtNum>(), 8);
    }
}
