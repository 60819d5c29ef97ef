"""graphop.graph: the morphology graph as numpy arrays, equal to ``cargo xtask graph``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import MODELS, xtask

import graphop


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_graph_matches_xtask_graph_json(family):
    path = MODELS / f"{family}.xml"
    g = graphop.graph(path)
    ref = json.loads(xtask("graph", str(path), "--json"))
    assert list(g.node_names) == [n["name"] for n in ref["nodes"]]
    assert list(g.node_static_columns) == ref["node_static"]["columns"]
    assert list(g.edge_static_columns) == ref["edge_static"]["columns"]
    assert g.node_static.tolist() == ref["node_static"]["rows"]
    assert g.edge_static.tolist() == ref["edge_static"]["rows"]
    # `xtask graph --json` writes the incidence sparsely: (node, edge, ±1) entries.
    sparse = ref["incidence"]
    dense = np.zeros((sparse["rows"], sparse["columns"]))
    for node, edge, sign in sparse["entries"]:
        dense[node, edge] = sign
    assert g.incidence.shape == dense.shape
    assert g.incidence.tolist() == dense.tolist()
    assert g.edges.tolist() == [[e["parent"], e["child"]] for e in ref["joint_edges"]]
    assert g.actuator_edges.tolist() == [a["joint_edge"] for a in ref["actuator_edges"]]
    assert g.node_parent.tolist() == [-1 if n["parent"] is None else n["parent"] for n in ref["nodes"]]
    assert g.node_static.dtype == np.float64 and g.edges.dtype == np.int64


def test_a_variant_graph_differs_where_its_morphology_does():
    canonical = graphop.graph(MODELS / "hopper.xml")
    v = graphop.splits("hopper").split("extrapolation")[0]
    g = v.graph()
    assert g.node_names == canonical.node_names
    assert g.node_static.shape == canonical.node_static.shape
    assert not np.array_equal(g.node_static, canonical.node_static)
    np.testing.assert_array_equal(g.node_column("mass"), g.node_static[:, g.node_static_columns.index("mass")])


def test_bad_files_raise_with_the_rust_message(tmp_path):
    with pytest.raises(graphop.GraphopError, match="no such MJCF file"):
        graphop.graph(tmp_path / "missing.xml")
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body name='a'>")
    with pytest.raises(graphop.GraphopError) as e:
        graphop.graph(broken)
    assert str(e.value)
