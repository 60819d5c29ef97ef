"""graphop.splits: the benchmark's manifests as Python objects."""

from __future__ import annotations

import hashlib
import json

import pytest

import graphop


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_standard_manifest_is_the_published_one(family, root):
    published = json.loads((root / "docs/results/standard/manifest.json").read_text())
    manifest = graphop.splits(family, profile="standard")
    assert manifest.to_dict() == published["families"][family]["splits"]
    assert manifest.profile == "standard" and manifest.family == family


def test_variants_carry_their_mjcf_and_distances():
    m = graphop.splits("walker2d")
    assert m.counts()["train"] == 12
    for v in m.variants:
        assert hashlib.sha256(v.mjcf.encode()).hexdigest() == v.mjcf_sha256
        assert set(v.multipliers) == {"link_length", "link_mass", "torso_mass", "joint_damping", "actuator_gear"}
        assert v.nearest_train_distance >= 0.0
    train = m.split("train")
    assert [v.index for v in train] == list(range(len(train)))
    comp = m.split("composition")[0]
    assert comp.overrides and isinstance(comp.overrides[0], graphop.Override)
    assert m.variant("composition", comp.id) is comp
    assert m.variant("composition", 0) is comp
    assert len({v.mjcf for v in m.variants}) == len(m.variants)


def test_lookup_errors_name_the_problem():
    m = graphop.splits("hopper")
    n = m.counts()["extrapolation"]
    with pytest.raises(IndexError, match=f"has {n} variants"):
        m.variant("extrapolation", n)
    with pytest.raises(ValueError, match="unknown split"):
        m.split("validation")
    with pytest.raises(ValueError, match="no variant 'nope'"):
        m.variant("train", "nope")
    with pytest.raises(ValueError, match="unknown family"):
        graphop.splits("octopus")


def test_profile_files_and_errors(root, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text((root / "data/profiles/smoke.toml").read_text().replace('name = "smoke"', 'name = "mine"'))
    mine = graphop.splits("hopper", profile=str(path))
    smoke = graphop.splits("hopper", profile="smoke")
    assert mine.profile == "mine"
    assert mine.to_dict() == smoke.to_dict()
    # smoke keeps one extrapolation variant per stratum: each side of 5 quantities, one multi-factor
    assert smoke.counts()["extrapolation"] == 11
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'bad'\nsplit_seed = 0\n")
    with pytest.raises(graphop.GraphopError, match="missing field"):
        graphop.splits("hopper", profile=str(bad))
    with pytest.raises(graphop.GraphopError, match="not an embedded profile"):
        graphop.splits("hopper", profile="nightly")
