"""Morphology graphs of MJCF models as numpy arrays."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from . import _graphop


@dataclass(frozen=True)
class MorphologyGraph:
    """The morphology graph of an MJCF model (what ``cargo xtask graph`` prints).

    Nodes are the bodies in MuJoCo order (world excluded), joint edges run parent → child
    for the non-root hinge and slide joints, actuator edges sit on their joint edges.
    Index arrays use -1 for "none" (the root's parent, a joint without actuator).

    - ``node_static`` (``N × len(node_static_columns)``) and ``edge_static``
      (``E × len(edge_static_columns)``): the static attributes, columns named by the
      feature schema of graphop-morph;
    - ``edges`` (``E × 2``): parent and child node of each joint edge;
    - ``incidence`` (``N × E``): +1 at the parent, −1 at the child of each edge.
    """

    model: str | None
    node_names: tuple[str, ...]
    node_parent: np.ndarray
    node_body_type: np.ndarray
    node_static: np.ndarray
    node_static_columns: tuple[str, ...]
    edge_names: tuple[str, ...]
    edges: np.ndarray
    edge_actuator: np.ndarray
    edge_static: np.ndarray
    edge_static_columns: tuple[str, ...]
    actuator_names: tuple[str | None, ...]
    actuator_edges: np.ndarray
    root_joints: tuple[str, ...]
    incidence: np.ndarray
    root: int
    num_body_types: int

    def node_column(self, name: str) -> np.ndarray:
        """One static node attribute for every node, by column name."""
        return self.node_static[:, self.node_static_columns.index(name)]

    def edge_column(self, name: str) -> np.ndarray:
        """One static edge attribute for every joint edge, by column name."""
        return self.edge_static[:, self.edge_static_columns.index(name)]


def _matrix(flat_and_shape) -> np.ndarray:
    values, shape = flat_and_shape
    return np.asarray(values, dtype=np.float64).reshape(shape)


def _from_dict(d: dict) -> MorphologyGraph:
    edges = np.asarray(d["edges"], dtype=np.int64).reshape(-1, 2)
    return MorphologyGraph(
        model=d["model"],
        node_names=tuple(d["node_names"]),
        node_parent=np.asarray(d["node_parent"], dtype=np.int64),
        node_body_type=np.asarray(d["node_body_type"], dtype=np.int64),
        node_static=_matrix(d["node_static"]),
        node_static_columns=tuple(d["node_static_columns"]),
        edge_names=tuple(d["edge_names"]),
        edges=edges,
        edge_actuator=np.asarray(d["edge_actuator"], dtype=np.int64),
        edge_static=_matrix(d["edge_static"]),
        edge_static_columns=tuple(d["edge_static_columns"]),
        actuator_names=tuple(d["actuator_names"]),
        actuator_edges=np.asarray(d["actuator_edges"], dtype=np.int64),
        root_joints=tuple(d["root_joints"]),
        incidence=_matrix(d["incidence"]),
        root=int(d["root"]),
        num_body_types=int(d["num_body_types"]),
    )


def graph(mjcf_path: str | os.PathLike) -> MorphologyGraph:
    """The morphology graph of the MJCF file ``mjcf_path``."""
    return _from_dict(_graphop.graph_from_file(os.fspath(mjcf_path)))


def graph_of_text(mjcf: str) -> MorphologyGraph:
    """The morphology graph of an MJCF text."""
    return _from_dict(_graphop.graph_from_str(mjcf))
