"""Family names: graphop's (``hopper``) and gymnasium's (``Hopper``)."""

from __future__ import annotations

FAMILIES = ("hopper", "walker2d", "half_cheetah")

GYM_NAMES = {"hopper": "Hopper", "walker2d": "Walker2d", "half_cheetah": "HalfCheetah"}

_ALIASES = {
    "hopper": "hopper",
    "walker2d": "walker2d",
    "walker": "walker2d",
    "half_cheetah": "half_cheetah",
    "halfcheetah": "half_cheetah",
    "cheetah": "half_cheetah",
}


def family_name(family: str) -> str:
    """graphop's name of a family given either spelling (``HalfCheetah`` → ``half_cheetah``)."""
    if not isinstance(family, str):
        raise TypeError(f"family must be a string, got {family!r}")
    try:
        return _ALIASES[family.lower()]
    except KeyError:
        raise ValueError(
            f"unknown family {family!r}: expected one of {', '.join(FAMILIES)} "
            f"(or gymnasium's {', '.join(GYM_NAMES.values())})"
        ) from None
