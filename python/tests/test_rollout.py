"""The Python environment against ``cargo xtask rollout``: the same actions give the same
qpos, qvel and reward bit for bit, on canonical models and on benchmark variants."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import MODELS, xtask

import graphop

STEPS = 200


def rust_rollout(model, family, actions, tmp_path, seed):
    csv = tmp_path / "actions.csv"
    # repr() is the shortest text that parses back to the same float64.
    csv.write_text("\n".join(",".join(repr(float(a)) for a in row) for row in actions) + "\n")
    out = xtask("rollout", "--model", str(model), "--task", family, "--actions", str(csv), "--seed", str(seed), "--json")
    return [json.loads(line) for line in out.splitlines()]


@pytest.mark.parametrize("family", graphop.FAMILIES)
@pytest.mark.parametrize("split", [None, "extrapolation"])
def test_rollout_matches_xtask_bit_for_bit(family, split, tmp_path):
    if split is None:
        model = MODELS / f"{family}.xml"
        env = graphop.make(family, terminate_when_unhealthy=False)
    else:
        variant = graphop.splits(family).split(split)[1]
        model = tmp_path / f"{variant.id}.xml"
        model.write_text(variant.mjcf)
        env = graphop.make(family, split, 1, terminate_when_unhealthy=False)
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1.0, 1.0, size=(STEPS, env.action_space.shape[0]))
    reference = rust_rollout(model, family, actions, tmp_path, seed=5)
    assert len(reference) == STEPS
    env.reset(seed=5)
    # gymnasium's termination, from a second environment that does terminate.
    terminating = graphop.make(family) if split is None else graphop.make(family, split, 1)
    terminating.reset(seed=5)
    ended = False
    for t, (action, want) in enumerate(zip(actions, reference)):
        _, reward, _, truncated, info = env.step(action)
        assert not truncated
        assert info["qpos"].tolist() == want["qpos"], f"qpos at step {t}"
        assert info["qvel"].tolist() == want["qvel"], f"qvel at step {t}"
        assert reward == want["reward"], f"reward at step {t}"
        if not ended:
            _, r2, terminated, _, _ = terminating.step(action)
            assert r2 == reward
            assert terminated == want["terminated"], f"terminated at step {t}"
            ended = terminated
    if family != "half_cheetah":
        assert any(step["terminated"] for step in reference), "random actions should topple the robot"


def test_float32_actions_are_stepped_as_their_float64_values(tmp_path):
    env = graphop.make("walker2d", terminate_when_unhealthy=False)
    env.action_space.seed(3)
    actions = np.stack([env.action_space.sample() for _ in range(50)])
    assert actions.dtype == np.float32
    reference = rust_rollout(MODELS / "walker2d.xml", "walker2d", actions.astype(np.float64), tmp_path, seed=0)
    env.reset(seed=0)
    for action, want in zip(actions, reference):
        _, reward, _, _, info = env.step(action)
        assert info["qpos"].tolist() == want["qpos"]
        assert reward == want["reward"]
