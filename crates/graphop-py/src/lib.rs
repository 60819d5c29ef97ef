//! Python bindings of graphop (PyO3, abi3): the native module `graphop._graphop` under the
//! pure-Python `graphop` package (`python/graphop`).
//!
//! The module is deliberately thin: it hands plain Python values (lists, dicts, tuples,
//! bytearrays) to the Python layer, which builds the gymnasium environment, the numpy
//! arrays and the dataclasses. Every fallible call returns a `PyResult`; a Rust error
//! becomes a `graphop.GraphopError` carrying the error's message and its causes, and no
//! code path here panics on user input.
//!
//! - [`env`]: `RustEnv`, one `graphop_sim::LocomotionEnv` (gymnasium v5 rules);
//! - [`assets`]: the canonical models, the split table and the benchmark profiles,
//!   embedded at build time;
//! - [`splits`]: a profile's split set as the manifest JSON plus every variant's MJCF;
//! - [`graph`]: the morphology graph of an MJCF model;
//! - [`dataset`]: a split's datasets (collected through the content-hash cache) as the
//!   D4RL arrays of the `.npz` export;
//! - [`evaluate`]: `RustScoring`, a split scored by the benchmark's own path
//!   (`graphop_bench::external`) for a predictor written in Python.
//!
//! No `unsafe` is written here (`tests/tidy.rs` checks the sources); the lint cannot be
//! forbidden because PyO3's macros expand to `unsafe` FFI glue.

#![warn(missing_docs)]

use pyo3::exceptions::PyException;
use pyo3::prelude::*;

pub mod assets;
pub mod dataset;
pub mod env;
pub mod error;
pub mod evaluate;
pub mod graph;
pub mod splits;

pub use error::BindingError;

pyo3::create_exception!(
    _graphop,
    GraphopError,
    PyException,
    "An error of graphop's Rust core (MuJoCo, MJCF, splits, datasets); the message is the Rust error's."
);

/// The native module `graphop._graphop`.
#[pymodule]
fn _graphop(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("GraphopError", m.py().get_type::<GraphopError>())?;
    m.add("MUJOCO_VERSION", graphop_sim::bound_version())?;
    m.add_class::<env::RustEnv>()?;
    m.add_function(wrap_pyfunction!(assets::canonical_mjcf, m)?)?;
    m.add_function(wrap_pyfunction!(assets::profile_names, m)?)?;
    m.add_function(wrap_pyfunction!(splits::split_manifest, m)?)?;
    m.add_function(wrap_pyfunction!(graph::graph_from_file, m)?)?;
    m.add_function(wrap_pyfunction!(graph::graph_from_str, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::d4rl_dataset, m)?)?;
    m.add_class::<evaluate::RustScoring>()?;
    m.add_function(wrap_pyfunction!(evaluate::summarize, m)?)?;
    Ok(())
}
