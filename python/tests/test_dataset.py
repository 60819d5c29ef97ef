"""graphop.load_dataset: the D4RL arrays of ``cargo xtask export --format npz``."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import xtask

import graphop


def section(text: str, name: str) -> str:
    """The body of one top-level ``[name]`` table of a TOML text."""
    out, inside = [], False
    for line in text.splitlines():
        if re.fullmatch(r"\[\[?[a-z_.]+\]\]?\s*", line):
            inside = line.strip() == f"[{name}]"
            continue
        if inside:
            out.append(line)
    return "\n".join(out) + "\n"


def test_smoke_train_split_equals_the_npz_export(root, tmp_path):
    profile = (root / "data/profiles/smoke.toml").read_text()
    spec, collection = tmp_path / "spec.toml", tmp_path / "collection.toml"
    spec.write_text(section(profile, "splits"))
    collection.write_text(section(profile, "collection"))
    out = tmp_path / "hopper_train.npz"
    xtask(
        "export", "--family", "hopper", "--seed", "0", "--spec", str(spec), "--collection", str(collection),
        "--split", "train", "--data", str(tmp_path / "xtask-data"), "--out", str(out),
    )
    got = graphop.load_dataset("hopper", "train", profile="smoke", data_dir=tmp_path / "py-data")
    with np.load(out, allow_pickle=False) as want:
        assert sorted(got) == sorted(want.files)
        for key in want.files:
            assert got[key].dtype == want[key].dtype, key
            assert got[key].shape == want[key].shape, key
            assert got[key].tobytes() == want[key].tobytes(), key
    ids = [v.id for v in graphop.splits("hopper", "smoke").split("train")]
    assert got["variant_ids"].tolist() == ids


def test_layout_and_cache_reuse(tmp_path):
    data = graphop.load_dataset("hopper", "extrapolation", profile="smoke", data_dir=tmp_path)
    n = data["observations"].shape[0]
    assert data["observations"].shape == (n, 11) and data["observations"].dtype == np.float32
    assert data["infos/qpos"].shape == (n, 6) and data["infos/qpos"].dtype == np.float64
    ends = data["terminals"] | data["timeouts"]
    assert not np.any(data["terminals"] & data["timeouts"])
    # Every segment (4 per variant in the smoke profile, 30 steps each) ends exactly once.
    assert np.all(ends.reshape(-1, 30)[:, -1] | ~data["timeouts"].reshape(-1, 30)[:, -1])
    assert np.all(data["timeouts"].reshape(-1, 30)[:, :-1] == False)  # noqa: E712
    files = sorted(p.name for p in (tmp_path / "hopper").iterdir())
    again = graphop.load_dataset("hopper", "extrapolation", profile="smoke", data_dir=tmp_path)
    assert sorted(p.name for p in (tmp_path / "hopper").iterdir()) == files
    for key in data:
        assert again[key].tobytes() == data[key].tobytes()


def test_bad_requests_raise_graphop_errors(tmp_path):
    with pytest.raises(graphop.GraphopError, match="unknown split `validation`"):
        graphop.load_dataset("hopper", "validation", profile="smoke", data_dir=tmp_path)
    with pytest.raises(graphop.GraphopError, match="no corner_train variants"):
        graphop.load_dataset("hopper", "corner_train", profile="smoke", data_dir=tmp_path)
