//! The morphology graph of an MJCF model (what `cargo xtask graph` prints) as plain
//! columns: names, indices and row-major static attribute matrices with their column names.

use std::path::PathBuf;

use graphop_mjcf::Mjcf;
use graphop_morph::{EDGE_STATIC_NAMES, MorphologyGraph, NODE_STATIC_NAMES};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::error::{BindingError, Result};

/// Index of an optional entry, -1 for none.
fn index_or_minus_one(i: Option<usize>) -> i64 {
    i.map_or(-1, |i| i as i64)
}

/// Flattens fixed-width rows.
fn flat<const N: usize>(rows: &[[f64; N]]) -> Vec<f64> {
    rows.iter().flatten().copied().collect()
}

/// The graph's arrays as a dict of lists (matrices flattened row-major, with their shape).
fn to_dict<'py>(py: Python<'py>, g: &MorphologyGraph) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let (n, m) = (g.nodes.len(), g.joint_edges.len());
    d.set_item("model", g.model.as_deref())?;
    d.set_item("root", g.root)?;
    d.set_item("num_body_types", g.num_body_types)?;
    d.set_item(
        "node_names",
        g.nodes.iter().map(|x| x.name.as_str()).collect::<Vec<_>>(),
    )?;
    let parents: Vec<i64> = g
        .nodes
        .iter()
        .map(|x| index_or_minus_one(x.parent))
        .collect();
    d.set_item("node_parent", parents)?;
    let types: Vec<usize> = g.nodes.iter().map(|x| x.body_type).collect();
    d.set_item("node_body_type", types)?;
    d.set_item(
        "node_static",
        (flat(&g.node_static()), (n, NODE_STATIC_NAMES.len())),
    )?;
    d.set_item("node_static_columns", NODE_STATIC_NAMES.to_vec())?;
    let names: Vec<&str> = g.joint_edges.iter().map(|e| e.name.as_str()).collect();
    d.set_item("edge_names", names)?;
    // An edge from the world (an actuated joint of a root body) has parent -1.
    let pairs: Vec<[i64; 2]> = g
        .joint_edges
        .iter()
        .map(|e| [index_or_minus_one(e.parent), e.child as i64])
        .collect();
    d.set_item("edges", pairs)?;
    let acts: Vec<i64> = g
        .joint_edges
        .iter()
        .map(|e| index_or_minus_one(e.actuator))
        .collect();
    d.set_item("edge_actuator", acts)?;
    d.set_item(
        "edge_static",
        (flat(&g.edge_static()), (m, EDGE_STATIC_NAMES.len())),
    )?;
    d.set_item("edge_static_columns", EDGE_STATIC_NAMES.to_vec())?;
    let act_names: Vec<Option<&str>> = g.actuator_edges.iter().map(|a| a.name.as_deref()).collect();
    d.set_item("actuator_names", act_names)?;
    let act_edges: Vec<usize> = g.actuator_edges.iter().map(|a| a.joint_edge).collect();
    d.set_item("actuator_edges", act_edges)?;
    let root_joints: Vec<&str> = g.root_joints.iter().map(|j| j.name.as_str()).collect();
    d.set_item("root_joints", root_joints)?;
    d.set_item("incidence", (g.incidence(), (n, m)))?;
    Ok(d)
}

/// The morphology graph of an MJCF file (includes resolved from its folder).
#[pyfunction]
pub fn graph_from_file<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let build = || -> Result<MorphologyGraph> {
        if !path.is_file() {
            return Err(BindingError::Request(format!(
                "{}: no such MJCF file",
                path.display()
            )));
        }
        Ok(MorphologyGraph::from_mjcf(&Mjcf::parse_file(&path)?)?)
    };
    to_dict(py, &build()?)
}

/// The morphology graph of an MJCF text.
#[pyfunction]
pub fn graph_from_str<'py>(py: Python<'py>, mjcf: &str) -> PyResult<Bound<'py, PyDict>> {
    let g = MorphologyGraph::from_mjcf_str(mjcf).map_err(BindingError::from)?;
    to_dict(py, &g)
}
