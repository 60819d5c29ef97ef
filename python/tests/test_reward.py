"""Reward, termination and observation recomputed in Python from qpos/qvel with gymnasium
v5's formulas and constants (written out here, independent of the Rust code): a broken
reward term, healthy rule or observation fails these tests."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest

import graphop

# gymnasium 1.x Hopper-v5 / Walker2d-v5 / HalfCheetah-v5 defaults.
V5 = {
    "hopper": dict(
        frame_skip=4, timestep=0.002, forward=1.0, ctrl=1e-3, healthy=1.0,
        z=(0.7, math.inf), angle=(-0.2, 0.2), state=(-100.0, 100.0), clip=10.0, noise=5e-3,
    ),
    "walker2d": dict(
        frame_skip=4, timestep=0.002, forward=1.0, ctrl=1e-3, healthy=1.0,
        z=(0.8, 2.0), angle=(-1.0, 1.0), state=None, clip=10.0, noise=5e-3,
    ),
    "half_cheetah": dict(
        frame_skip=5, timestep=0.01, forward=1.0, ctrl=0.1, healthy=None,
        z=None, angle=None, state=None, clip=None, noise=0.1,
    ),
}


def is_healthy(c, qpos, qvel):
    """gymnasium v5's is_healthy (strict bounds)."""
    if c["healthy"] is None:
        return True
    z, angle = qpos[1], qpos[2]
    ok = c["z"][0] < z < c["z"][1] and c["angle"][0] < angle < c["angle"][1]
    if c["state"] is not None:
        state = np.concatenate([qpos, qvel])[2:]
        ok = ok and bool(np.all((c["state"][0] < state) & (state < c["state"][1])))
    return ok


def observation(c, qpos, qvel):
    v = qvel if c["clip"] is None else np.clip(qvel, -c["clip"], c["clip"])
    return np.concatenate([qpos[1:], v])


def check_episode(family, env, steps, seed, terminate):
    c = V5[family]
    dt = c["timestep"] * c["frame_skip"]
    v = env.unwrapped.variant
    if v is None:
        zero = graphop.make(family, reset_noise_scale=0.0)
    else:
        zero = graphop.make(family, v.split, v.index, reset_noise_scale=0.0)
    init_qpos = zero.reset(seed=0)[1]["qpos"]  # gymnasium's init_qpos: no noise
    obs, info = env.reset(seed=seed)
    qpos, qvel = info["qpos"], info["qvel"]
    np.testing.assert_array_equal(obs, observation(c, qpos, qvel))
    assert np.all(np.abs(qpos - init_qpos) <= c["noise"])
    rng = np.random.default_rng(seed)
    unhealthy = 0
    for t in range(steps):
        action = rng.uniform(-1.2, 1.2, size=env.action_space.shape)
        obs, reward, terminated, truncated, info = env.step(action)
        new_qpos, new_qvel = info["qpos"], info["qvel"]
        x_velocity = (new_qpos[0] - qpos[0]) / dt
        ctrl_cost = c["ctrl"] * float(np.sum(np.square(action)))
        healthy = is_healthy(c, new_qpos, new_qvel)
        unhealthy += not healthy
        assert info["x_position"] == new_qpos[0]
        assert info["x_velocity"] == pytest.approx(x_velocity, rel=1e-9, abs=1e-12), t
        assert info["reward_forward"] == pytest.approx(c["forward"] * x_velocity, rel=1e-9, abs=1e-12), t
        assert info["reward_ctrl"] == pytest.approx(-ctrl_cost, rel=1e-12), t
        expected = c["forward"] * x_velocity - ctrl_cost
        if c["healthy"] is not None:
            survive = c["healthy"] if healthy else 0.0
            assert info["reward_survive"] == survive, t
            assert info["z_distance_from_origin"] == pytest.approx(new_qpos[1] - init_qpos[1], abs=1e-15)
            expected += survive
        else:
            assert "reward_survive" not in info and "z_distance_from_origin" not in info
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12), t
        assert terminated == (terminate and not healthy), t
        np.testing.assert_array_equal(obs, observation(c, new_qpos, new_qvel))
        qpos, qvel = new_qpos, new_qvel
        if terminated or truncated:
            return t + 1, unhealthy
    return steps, unhealthy


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_reward_terms_match_gymnasium_v5_formulas(family):
    env = graphop.make(family, terminate_when_unhealthy=False)
    steps, unhealthy = check_episode(family, env, 300, seed=2, terminate=False)
    assert steps == 300
    if family != "half_cheetah":
        # Both branches of the healthy reward were exercised.
        assert 0 < unhealthy < 300


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_variants_follow_the_same_rules_and_terminate(family):
    env = graphop.make(family, "extrapolation", 2)
    steps, _ = check_episode(family, env, 1000, seed=9, terminate=True)
    if family != "half_cheetah":
        assert steps < 1000, "an unhealthy state ends the episode"


GYM_INFO_KEYS = {
    "hopper": ["x_position", "z_distance_from_origin", "x_velocity", "reward_forward", "reward_ctrl", "reward_survive"],
    "walker2d": ["x_position", "z_distance_from_origin", "x_velocity", "reward_forward", "reward_ctrl", "reward_survive"],
    "half_cheetah": ["x_position", "x_velocity", "reward_forward", "reward_ctrl"],
}


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_info_has_gymnasiums_keys_in_order_then_the_state(family):
    env = graphop.make(family)
    _, info = env.reset(seed=0)
    assert list(info) == [k for k in GYM_INFO_KEYS[family] if k in ("x_position", "z_distance_from_origin")] + [
        "qpos",
        "qvel",
    ]
    _, _, _, _, info = env.step(env.action_space.sample())
    assert list(info) == GYM_INFO_KEYS[family] + ["qpos", "qvel"]
    assert info["qpos"].dtype == np.float64 and info["qvel"].dtype == np.float64


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_observation_can_include_the_root_x(family):
    plain = graphop.make(family)
    with_x = graphop.make(family, exclude_current_positions_from_observation=False)
    assert with_x.observation_space.shape[0] == plain.observation_space.shape[0] + 1
    a, info = with_x.reset(seed=1)
    b, _ = plain.reset(seed=1)
    assert a[0] == info["qpos"][0] and a[1:].tobytes() == b.tobytes()
    action = np.full(plain.action_space.shape, 0.5)
    a, _, _, _, info = with_x.step(action)
    b, _, _, _, _ = plain.step(action)
    assert a[0] == info["qpos"][0] and a[1:].tobytes() == b.tobytes()


def test_vector_envs_step_every_copy():
    envs = gymnasium.make_vec("graphop/Walker2d-extrapolation-1", num_envs=2, vectorization_mode="sync")
    obs, _ = envs.reset(seed=[3, 3])
    assert obs.shape == (2, 17) and obs[0].tobytes() == obs[1].tobytes()
    actions = np.array([np.zeros(6), np.ones(6)])
    obs, rewards, _, _, _ = envs.step(actions)
    assert obs[0].tobytes() != obs[1].tobytes() and rewards[0] != rewards[1]
    envs.close()


@pytest.mark.parametrize("family", graphop.FAMILIES)
def test_reset_noise_scale_is_gymnasiums_keyword(family):
    noise = V5[family]["noise"]
    default = graphop.make(family)
    exact = graphop.make(family, reset_noise_scale=0.0)
    wide = graphop.make(family, reset_noise_scale=0.3)
    q0 = exact.reset(seed=1)[1]["qpos"]
    assert not np.any(exact.reset(seed=2)[1]["qvel"])
    np.testing.assert_array_equal(exact.reset(seed=2)[1]["qpos"], q0)
    d = default.reset(seed=1)[1]["qpos"] - q0
    w = wide.reset(seed=1)[1]["qpos"] - q0
    # The same normalized draws, scaled: the wide offsets are the default ones × 0.3 / noise.
    np.testing.assert_allclose(w, d * (0.3 / noise), rtol=1e-9, atol=1e-15)
    assert np.max(np.abs(w)) > noise
