"""gymnasium ids of graphop's environments."""

from __future__ import annotations

import gymnasium

from ._names import FAMILIES, GYM_NAMES, family_name
from ._splits import SPLITS, splits

#: The profile whose split sets get registered ids (the published results' profile).
DEFAULT_PROFILE = "quick"

#: gymnasium's time limit of the three v5 tasks.
MAX_EPISODE_STEPS = 1000

_ENTRY_POINT = "graphop.env:GraphopEnv"


def canonical_id(family: str) -> str:
    """``graphop/Hopper-v5`` and its siblings: the canonical model of a family."""
    return f"graphop/{GYM_NAMES[family_name(family)]}-v5"


def variant_id(family: str, split: str, index: int, profile: str = DEFAULT_PROFILE) -> str:
    """``graphop/Hopper-extrapolation-3``: variant ``index`` of a split (other profiles than
    the default carry their name: ``graphop/Hopper-smoke-extrapolation-0``)."""
    tag = "" if profile == DEFAULT_PROFILE else f"{profile}-"
    return f"graphop/{GYM_NAMES[family_name(family)]}-{tag}{split}-{index}"


def _register(env_id: str, **kwargs) -> None:
    if env_id not in gymnasium.registry:
        gymnasium.register(
            id=env_id,
            entry_point=_ENTRY_POINT,
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=kwargs,
        )


def register_profile(profile: str) -> list[str]:
    """Registers the canonical ids and one id per variant of ``profile``'s split sets of the
    three families; returns the variant ids. Done for :data:`DEFAULT_PROFILE` on import."""
    for family in FAMILIES:
        _register(canonical_id(family), family=family)
    ids = []
    for family in FAMILIES:
        manifest = splits(family, profile)
        for split in SPLITS:
            for v in manifest.split(split):
                env_id = variant_id(family, split, v.index, profile)
                _register(env_id, family=family, split=split, variant=v.index, profile=profile)
                ids.append(env_id)
    return ids
