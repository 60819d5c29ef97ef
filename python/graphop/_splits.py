"""A benchmark profile's split set of one family, as Python objects."""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from typing import Any

from . import _graphop
from ._names import family_name

SPLITS = (
    "train",
    "interpolation",
    "extrapolation",
    "composition",
    "corner_train",
    "corner_test",
    "topology",
)


@dataclass(frozen=True)
class Override:
    """An override of one quantity on a named body group (e.g. distal link_length 1.25)."""

    group: str
    quantity: str
    value: float


@dataclass(frozen=True)
class Variant:
    """One morphology variant of a split set.

    ``index`` is its position inside its split (the ``N`` of ``graphop/Hopper-<split>-N``),
    ``multipliers`` the five family-wide multipliers, ``mjcf`` the variant's MJCF text (whose
    SHA-256 is ``mjcf_sha256``), ``nearest_train_distance`` the normalized distance to the
    nearest morphology of its training split and ``extra_links`` the links appended to each
    distal chain (non-zero on the ``topology`` split only).
    """

    id: str
    split: str
    index: int
    multipliers: dict[str, float]
    overrides: tuple[Override, ...]
    mjcf_sha256: str
    nearest_train_distance: float
    mjcf: str = field(repr=False)
    extra_links: int = 0

    def graph(self):
        """The morphology graph of this variant's MJCF (see :func:`graphop.graph`)."""
        from ._graph import graph_of_text

        return graph_of_text(self.mjcf)

    def to_dict(self) -> dict[str, Any]:
        """The variant's entry of the benchmark's ``manifest.json`` (no MJCF text)."""
        entry: dict[str, Any] = {
            "id": self.id,
            "split": self.split,
            "multipliers": dict(self.multipliers),
            "overrides": [vars(o).copy() for o in self.overrides],
        }
        if self.extra_links:
            entry["extra_links"] = self.extra_links
        entry["mjcf_sha256"] = self.mjcf_sha256
        entry["nearest_train_distance"] = self.nearest_train_distance
        return entry


@dataclass(frozen=True)
class SplitManifest:
    """The split set of ``family`` under benchmark profile ``profile``.

    The variants are in manifest order (grouped by split, in :data:`SPLITS` order); test
    splits are cut to the profile's ``max_test_variants_per_split`` as ``cargo xtask
    bench-splits`` cuts them, so this is the set the benchmark trains and evaluates on.
    """

    family: str
    profile: str
    exclusion_radius: float
    variants: tuple[Variant, ...]

    def split(self, name: str) -> tuple[Variant, ...]:
        """The variants of one split, in order."""
        if name not in SPLITS:
            raise ValueError(f"unknown split {name!r} (expected one of: {', '.join(SPLITS)})")
        return tuple(v for v in self.variants if v.split == name)

    def variant(self, split: str, variant: int | str) -> Variant:
        """A variant of ``split`` by its index inside the split or by its id."""
        members = self.split(split)
        if isinstance(variant, str):
            for v in members:
                if v.id == variant:
                    return v
            raise ValueError(f"{self.family} split {split} of profile {self.profile} has no variant {variant!r}")
        if isinstance(variant, bool) or not isinstance(variant, int):
            raise TypeError(f"variant must be an index or an id, got {variant!r}")
        if not 0 <= variant < len(members):
            raise IndexError(
                f"{self.family} split {split} of profile {self.profile} has {len(members)} variants, "
                f"no index {variant}"
            )
        return members[variant]

    def counts(self) -> dict[str, int]:
        """Variants per split."""
        return {s: len(self.split(s)) for s in SPLITS}

    def to_dict(self) -> dict[str, Any]:
        """The manifest as the benchmark's ``manifest.json`` stores it under ``splits``."""
        return {
            "exclusion_radius": self.exclusion_radius,
            "family": self.family,
            "variants": [v.to_dict() for v in self.variants],
        }


def _build(family: str, profile: str) -> SplitManifest:
    name, text, mjcf = _graphop.split_manifest(family, profile)
    doc = json.loads(text)
    seen: dict[str, int] = {}
    variants = []
    for entry, xml in zip(doc["variants"], mjcf, strict=True):
        index = seen.get(entry["split"], 0)
        seen[entry["split"]] = index + 1
        variants.append(
            Variant(
                id=entry["id"],
                split=entry["split"],
                index=index,
                multipliers=dict(entry["multipliers"]),
                overrides=tuple(Override(**o) for o in entry["overrides"]),
                mjcf_sha256=entry["mjcf_sha256"],
                nearest_train_distance=entry["nearest_train_distance"],
                mjcf=xml,
                extra_links=entry.get("extra_links", 0),
            )
        )
    return SplitManifest(doc["family"], name, doc["exclusion_radius"], tuple(variants))


@functools.lru_cache(maxsize=32)
def _embedded(family: str, profile: str) -> SplitManifest:
    return _build(family, profile)


def splits(family: str, profile: str = "quick") -> SplitManifest:
    """The split set of ``family`` under a benchmark profile.

    ``profile`` is an embedded profile (``"smoke"``, ``"quick"``, ``"paper"``, the files of
    ``data/profiles/``) or the path of a profile TOML file. Only the profile's
    ``split_seed``, ``[splits]``, ``max_test_variants_per_split`` and ``[collection]`` are
    read. Embedded profiles are generated once per process and cached.
    """
    family = family_name(family)
    if profile in _graphop.profile_names():
        return _embedded(family, profile)
    return _build(family, str(profile))
