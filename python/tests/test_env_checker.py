"""gymnasium's own environment checker on every family, canonical and variant."""

from __future__ import annotations

import warnings

import gymnasium
import pytest
from gymnasium.utils.env_checker import check_env

import graphop


@pytest.mark.parametrize("family", graphop.FAMILIES)
@pytest.mark.parametrize("split", [None, "extrapolation", "corner_test"])
def test_check_env_passes_without_warnings(family, split):
    env = graphop.make(family) if split is None else graphop.make(family, split, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test, except the
        # one about gymnasium v5's own unbounded observation Box (its MuJoCo envs get it too)
        warnings.filterwarnings("ignore", message=r".*Box observation space (minimum|maximum) value is")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_spaces_and_time_limit_are_gymnasium_v5s(family):
    dims = {"hopper": (11, 3), "walker2d": (17, 6), "half_cheetah": (17, 6)}[family]
    env = graphop.make(family)
    assert env.observation_space.shape == (dims[0],)
    assert env.observation_space.dtype.name == "float64"
    assert env.action_space.shape == (dims[1],)
    assert env.action_space.dtype.name == "float32"
    assert env.spec.max_episode_steps == 1000
    assert env.unwrapped.dt == {"hopper": 0.008, "walker2d": 0.008, "half_cheetah": 0.05}[family]
    short = graphop.make(family, max_episode_steps=3, terminate_when_unhealthy=False)
    short.reset(seed=1)
    flags = [short.step(short.action_space.sample() * 0)[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_registered_ids_cover_every_variant_of_the_default_profile():
    ids = [i for i in gymnasium.registry if i.startswith("graphop/")]
    total = sum(len(graphop.splits(f).variants) for f in graphop.FAMILIES)
    assert len(ids) == 3 + total
    assert "graphop/Hopper-extrapolation-3" in gymnasium.registry
    assert "graphop/HalfCheetah-v5" in gymnasium.registry
    by_id = gymnasium.make("graphop/Hopper-extrapolation-3")
    by_call = graphop.make("hopper", "extrapolation", 3)
    assert by_id.unwrapped.variant == by_call.unwrapped.variant
    assert by_call.spec.id == "graphop/Hopper-extrapolation-3"
    assert graphop.make("hopper").spec.id == "graphop/Hopper-v5"
    assert by_id.unwrapped.variant.id == graphop.splits("hopper").split("extrapolation")[3].id
    a, _ = by_id.reset(seed=4)
    b, _ = by_call.reset(seed=4)
    assert a.tobytes() == b.tobytes()
    other = graphop.register_profile("smoke")
    assert "graphop/Hopper-smoke-extrapolation-0" in other
    smoke = gymnasium.make("graphop/Hopper-smoke-extrapolation-0")
    assert smoke.unwrapped.variant == graphop.splits("hopper", "smoke").split("extrapolation")[0]
