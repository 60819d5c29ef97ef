"""A split's datasets as numpy arrays in the D4RL layout of the ``.npz`` export."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import _graphop
from ._names import family_name


def default_data_dir() -> Path:
    """``$GRAPHOP_DATA``, else ``~/.cache/graphop/datasets``."""
    env = os.environ.get("GRAPHOP_DATA")
    return Path(env) if env else Path.home() / ".cache" / "graphop" / "datasets"


def load_dataset(
    family: str,
    split: str = "train",
    *,
    profile: str = "quick",
    data_dir: str | os.PathLike | None = None,
) -> dict[str, np.ndarray]:
    """The datasets of one split of a profile's split set, as D4RL-style numpy arrays.

    The keys and dtypes are those of ``cargo xtask export --format npz``: ``observations``,
    ``next_observations``, ``actions``, ``rewards`` (float32), ``terminals``, ``timeouts``
    (bool), ``infos/qpos``, ``infos/qvel`` (float64), ``infos/healthy`` (bool),
    ``infos/variant``, ``infos/segment`` (int32) and ``variant_ids``. One row per transition;
    every segment is an episode ending in a timeout. Missing datasets are collected (with the
    profile's ``[collection]`` config) and cached by content hash under
    ``data_dir/<family>/`` (default :func:`default_data_dir`); passing a benchmark run's
    ``results/<profile>/data`` reuses its files.
    """
    directory = Path(data_dir) if data_dir is not None else default_data_dir()
    raw = _graphop.d4rl_dataset(family_name(family), split, str(profile), os.fspath(directory))
    return {
        name: np.frombuffer(data, dtype=np.dtype(descr)).reshape(shape)
        for name, descr, shape, data in raw
    }
