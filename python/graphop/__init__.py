"""graphop from Python: gymnasium environments of the MuJoCo morphology-parameter
benchmark (Hopper, Walker2d, HalfCheetah on MuJoCo 2.2.2, stepped by graphop's Rust code),
the benchmark's split manifests, morphology graphs and datasets, and the benchmark's own
scoring of a world model written in Python (:func:`evaluate`).

>>> import graphop
>>> env = graphop.make("hopper", "extrapolation", 0)   # a gymnasium.Env
>>> obs, info = env.reset(seed=0)
>>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

gymnasium ids are registered on import: ``graphop/Hopper-v5``, ``graphop/Walker2d-v5``,
``graphop/HalfCheetah-v5`` (canonical models) and ``graphop/<Family>-<split>-<index>`` for
every variant of the ``quick`` profile's split sets (e.g. ``graphop/Hopper-extrapolation-3``).
"""

from __future__ import annotations

from typing import Any

import gymnasium

from ._dataset import default_data_dir, load_dataset
from ._evaluate import Evaluation, Interval, Rollouts, Row, evaluate
from ._graph import MorphologyGraph, graph
from ._graphop import MUJOCO_VERSION, GraphopError
from ._names import FAMILIES, GYM_NAMES, family_name
from ._registry import DEFAULT_PROFILE, canonical_id, register_profile, variant_id
from ._splits import SPLITS, Override, SplitManifest, Variant, splits
from .env import GraphopEnv

__all__ = [
    "DEFAULT_PROFILE",
    "Evaluation",
    "FAMILIES",
    "GYM_NAMES",
    "MUJOCO_VERSION",
    "SPLITS",
    "GraphopEnv",
    "GraphopError",
    "Interval",
    "MorphologyGraph",
    "Override",
    "Rollouts",
    "Row",
    "SplitManifest",
    "Variant",
    "canonical_id",
    "default_data_dir",
    "evaluate",
    "family_name",
    "graph",
    "load_dataset",
    "make",
    "register_profile",
    "splits",
    "variant_id",
]


def make(
    family: str,
    split: str | None = None,
    variant: int | str | None = None,
    *,
    profile: str = DEFAULT_PROFILE,
    **kwargs: Any,
) -> gymnasium.Env:
    """A gymnasium environment of ``family`` (``hopper``, ``walker2d``, ``half_cheetah``).

    ``make(family)`` is the canonical model (gymnasium's ``<Family>-v5``);
    ``make(family, split, variant)`` the variant of a split of ``profile``'s split set, by
    index inside the split or by id. It is ``gymnasium.make`` of the registered id, so the
    environment has gymnasium's wrappers (``TimeLimit`` of 1000 steps unless
    ``max_episode_steps`` says otherwise); other keyword arguments go to
    :class:`GraphopEnv` (``reset_noise_scale``, ``terminate_when_unhealthy``, ``xml_file``, …).
    """
    env_kwargs: dict[str, Any] = dict(kwargs)
    if isinstance(variant, int) and not isinstance(variant, bool) and split is not None:
        registered = variant_id(family, split, variant, profile)
        if registered in gymnasium.registry:
            return gymnasium.make(registered, **env_kwargs)
    if split is not None or variant is not None:
        env_kwargs.update(split=split, variant=variant)
    if profile != DEFAULT_PROFILE:
        env_kwargs["profile"] = profile
    return gymnasium.make(canonical_id(family), **env_kwargs)


register_profile(DEFAULT_PROFILE)
