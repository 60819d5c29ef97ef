//! Tidy checks of the workspace (as rust-analyzer's `tidy` tests): the layering invariants of
//! `docs/design.md` read from `cargo metadata`, `unsafe` only where the design allows it, and
//! every library crate denying undocumented public items.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A crate's direct dependencies on workspace crates (normal, build and dev alike).
type Edges = BTreeMap<String, Vec<String>>;

/// The dependencies that must never appear, per crate (`docs/design.md`, "Architecture
/// invariants"). A crate missing here may depend on nothing of the workspace but what its
/// floor allows below.
const FORBIDDEN: &[(&str, &[&str])] = &[
    ("graphop-mjcf", &["*"]),
    ("graphop-tensor", &["*"]),
    ("mujoco-sys", &["*"]),
    (
        "graphop-morph",
        &[
            "graphop-sim",
            "graphop-splits",
            "graphop-tensor",
            "graphop-wm",
            "graphop-plan",
            "graphop-bench",
        ],
    ),
    (
        "graphop-sim",
        &[
            "graphop-splits",
            "graphop-tensor",
            "graphop-wm",
            "graphop-plan",
            "graphop-bench",
        ],
    ),
    (
        "graphop-splits",
        &[
            "graphop-tensor",
            "graphop-wm",
            "graphop-plan",
            "graphop-bench",
        ],
    ),
    (
        "graphop-wm",
        &[
            "graphop-sim",
            "graphop-splits",
            "graphop-plan",
            "graphop-bench",
        ],
    ),
    ("graphop-plan", &["graphop-splits", "graphop-bench"]),
    ("graphop-bench", &["xtask"]),
];

/// Crates whose sources may contain `unsafe`, and the files it may live in: the MuJoCo
/// binding layer, the benches' raw-MuJoCo floor (what graphop-sim is measured against), and
/// the tensor core's counting allocator (a test of zero steady-state allocations).
const UNSAFE_ALLOWED: &[(&str, &[&str])] = &[
    ("mujoco-sys", &["src/lib.rs", "src/bindings.rs"]),
    (
        "graphop-sim",
        &[
            "src/runtime.rs",
            "src/model.rs",
            "src/data.rs",
            "benches/common/mod.rs",
            "benches/env_overhead.rs",
        ],
    ),
    ("graphop-tensor", &["tests/alloc.rs"]),
];

/// Files where `unsafe` need not carry a `SAFETY:` comment: generated bindings, and this file
/// (which names the keyword in strings).
const NO_SAFETY_CHECK: &[&str] = &["mujoco-sys/src/bindings.rs", "graphop/tests/tidy.rs"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Workspace crates and their workspace dependencies, from `cargo metadata`.
fn workspace_edges() -> (Edges, serde_json::Value) {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata is JSON");
    (edges_of(&meta), meta)
}

fn edges_of(meta: &serde_json::Value) -> Edges {
    let packages = meta["packages"].as_array().expect("packages");
    let names: Vec<&str> = packages.iter().filter_map(|p| p["name"].as_str()).collect();
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .expect("dependencies")
                .iter()
                .filter_map(|d| d["name"].as_str())
                .filter(|d| names.contains(d))
                .map(str::to_string)
                .collect();
            (p["name"].as_str().expect("name").to_string(), deps)
        })
        .collect()
}

/// Every dependency that breaks a layering rule, as `crate -> dependency`.
fn violations(edges: &Edges) -> Vec<String> {
    let mut out = Vec::new();
    for (krate, deps) in edges {
        if deps.iter().any(|d| d == "xtask") {
            out.push(format!("{krate} -> xtask"));
        }
        let Some((_, forbidden)) = FORBIDDEN.iter().find(|(c, _)| c == krate) else {
            continue;
        };
        for d in deps {
            if forbidden.contains(&"*") || forbidden.contains(&d.as_str()) {
                out.push(format!("{krate} -> {d}"));
            }
        }
    }
    out
}

#[test]
fn layering_invariants_hold() {
    let (edges, _) = workspace_edges();
    for krate in ["graphop-wm", "graphop-bench", "graphop-sim", "xtask"] {
        assert!(
            edges.contains_key(krate),
            "{krate} is not a workspace member"
        );
    }
    assert_eq!(violations(&edges), Vec::<String>::new());
    assert!(
        edges["xtask"].iter().any(|d| d == "graphop-bench"),
        "xtask must run the benchmark through graphop-bench"
    );
}

#[test]
fn a_forbidden_dependency_is_caught() {
    let (_, mut meta) = workspace_edges();
    let wm = meta["packages"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|p| p["name"] == "graphop-wm")
        .unwrap();
    wm["dependencies"]
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!({"name": "graphop-sim", "kind": null}));
    assert_eq!(
        violations(&edges_of(&meta)),
        vec!["graphop-wm -> graphop-sim".to_string()]
    );
}

#[test]
fn the_root_package_has_no_benchmark_dev_dependencies() {
    let (_, meta) = workspace_edges();
    let root_pkg = meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "graphop")
        .unwrap();
    let dev: Vec<&str> = root_pkg["dependencies"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|d| d["kind"] == "dev")
        .filter_map(|d| d["name"].as_str())
        .collect();
    assert_eq!(
        dev,
        vec!["serde_json"],
        "the facade's tests need only serde_json"
    );
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Lines of code (comments stripped) that use the `unsafe` keyword.
fn unsafe_lines(text: &str) -> Vec<usize> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| {
            let code = l.split("//").next().unwrap_or("");
            code.split(|c: char| !c.is_alphanumeric() && c != '_')
                .any(|w| w == "unsafe")
        })
        .map(|(i, _)| i + 1)
        .collect()
}

#[test]
fn unsafe_only_where_the_design_allows_and_with_a_safety_comment() {
    let (edges, _) = workspace_edges();
    let mut bad = Vec::new();
    for krate in edges.keys() {
        let dir = if krate == "graphop" {
            root()
        } else if krate == "xtask" {
            root().join("xtask")
        } else {
            root().join("crates").join(krate)
        };
        let allowed = UNSAFE_ALLOWED
            .iter()
            .find(|(c, _)| c == krate)
            .map(|(_, f)| *f);
        let mut files = Vec::new();
        for sub in ["src", "tests", "benches", "examples"] {
            if dir.join(sub).is_dir() {
                rust_files(&dir.join(sub), &mut files);
            }
        }
        for file in files {
            let rel = file
                .strip_prefix(&dir)
                .unwrap()
                .to_string_lossy()
                .to_string();
            let text = std::fs::read_to_string(&file).unwrap();
            bad.extend(unsafe_misuse(
                &text,
                &format!("{krate}/{rel}"),
                allowed,
                &rel,
            ));
        }
    }
    assert_eq!(
        bad,
        Vec::<String>::new(),
        "unsafe outside the binding layer or without SAFETY:"
    );
}

/// Where one file breaks the `unsafe` rules: the keyword outside the allowed files, or an
/// `unsafe` block without its `SAFETY:` comment inside them.
fn unsafe_misuse(text: &str, name: &str, allowed: Option<&[&str]>, rel: &str) -> Vec<String> {
    if NO_SAFETY_CHECK.contains(&name) {
        return Vec::new();
    }
    if allowed.is_some_and(|f| f.contains(&rel)) {
        return unsafe_blocks_without_safety(text, name);
    }
    let lines: Vec<&str> = text.lines().collect();
    unsafe_lines(text)
        .into_iter()
        .filter(|&l| !lines[l - 1].contains("forbid(unsafe_code)"))
        .map(|l| format!("{name}:{l}"))
        .collect()
}

/// `unsafe {` blocks not preceded (within three lines) by a `SAFETY:` comment.
fn unsafe_blocks_without_safety(text: &str, name: &str) -> Vec<String> {
    let lines: Vec<&str> = text.lines().collect();
    (0..lines.len())
        .filter(|&i| {
            lines[i]
                .split("//")
                .next()
                .unwrap_or("")
                .contains("unsafe {")
        })
        .filter(|&i| {
            !lines[i.saturating_sub(3)..=i]
                .iter()
                .any(|l| l.contains("SAFETY:"))
        })
        .map(|i| format!("{name}:{} has no SAFETY: comment", i + 1))
        .collect()
}

#[test]
fn every_library_crate_documents_its_public_items_and_forbids_unsafe() {
    let (edges, _) = workspace_edges();
    for krate in edges.keys().filter(|k| k.starts_with("graphop-")) {
        let lib = root().join("crates").join(krate).join("src/lib.rs");
        let text = std::fs::read_to_string(&lib).unwrap();
        assert!(
            text.contains("#![warn(missing_docs)]"),
            "{krate}: no #![warn(missing_docs)]"
        );
        // PyO3's macros expand to unsafe FFI glue, so graphop-py cannot forbid the lint; its
        // own sources are scanned like every other crate's.
        if krate == "graphop-py" {
            continue;
        }
        let may_use_unsafe = UNSAFE_ALLOWED
            .iter()
            .any(|(c, files)| c == krate && files.iter().any(|f| f.starts_with("src/")));
        assert_eq!(
            text.contains("#![forbid(unsafe_code)]"),
            !may_use_unsafe,
            "{krate}: #![forbid(unsafe_code)] must be set exactly where unsafe is not allowed"
        );
    }
}

/// The `thiserror` enums a source file derives, outside its `#[cfg(test)]` module.
fn error_enums(text: &str) -> Vec<String> {
    let code = text.split("#[cfg(test)]").next().unwrap_or(text);
    let lines: Vec<&str> = code.lines().collect();
    lines
        .iter()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with("#[derive(") && l.contains("thiserror::Error"))
        .filter_map(|(i, _)| {
            lines[i + 1..]
                .iter()
                .find(|l| !l.trim_start().starts_with("#["))
                .map(|l| l.trim().to_string())
        })
        .collect()
}

#[test]
fn every_library_crate_has_one_error_enum() {
    let (edges, _) = workspace_edges();
    for krate in edges.keys().filter(|k| k.starts_with("graphop-")) {
        let mut files = Vec::new();
        rust_files(&root().join("crates").join(krate).join("src"), &mut files);
        let enums: Vec<String> = files
            .iter()
            .flat_map(|f| error_enums(&std::fs::read_to_string(f).unwrap()))
            .collect();
        assert_eq!(enums.len(), 1, "{krate}: error types {enums:?}");
        assert!(enums[0].starts_with("pub enum "), "{krate}: {}", enums[0]);
    }
}

#[test]
fn a_second_error_enum_is_caught() {
    let text = "#[derive(Debug, thiserror::Error)]\npub enum AError {}\n\
                #[derive(Debug, Clone, thiserror::Error)]\n#[error(\"b\")]\npub struct BError;\n\
                #[cfg(test)]\nmod tests {\n#[derive(Debug, thiserror::Error)]\nenum T {}\n}";
    assert_eq!(
        error_enums(text),
        ["pub enum AError {}", "pub struct BError;"]
    );
}
