"""Rust errors reach Python as graphop.GraphopError with the Rust message; argument errors
as the usual Python exceptions."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import graphop


def test_bad_actions_raise_the_rust_message():
    env = graphop.make("hopper")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(np.zeros(2))
    with pytest.raises(graphop.GraphopError, match="not finite|non-finite|NaN"):
        env.step(np.array([0.0, np.nan, 0.0]))
    env.step(np.zeros(3))  # still usable


def test_stepping_after_termination_raises_until_reset():
    env = graphop.make("hopper")
    env.reset(seed=0)
    terminated = False
    for _ in range(1000):
        _, _, terminated, _, _ = env.step(np.ones(3))
        if terminated:
            break
    assert terminated
    with pytest.raises(graphop.GraphopError, match="episode"):
        env.step(np.zeros(3))
    env.reset(seed=1)
    env.step(np.zeros(3))


def test_bad_models_raise_the_mujoco_message(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='sphere' size='-1'/></worldbody></mujoco>")
    with pytest.raises(graphop.GraphopError) as e:
        graphop.make("hopper", xml_file=bad)
    assert "MuJoCo could not compile the model" in str(e.value)
    pendulum = tmp_path / "pendulum.xml"
    pendulum.write_text(
        "<mujoco><worldbody><body><joint name='hinge'/><geom size='0.1'/></body></worldbody>"
        "<actuator><motor joint='hinge' ctrlrange='-1 1' ctrllimited='true'/></actuator></mujoco>"
    )
    with pytest.raises(graphop.GraphopError, match="model does not fit task hopper"):
        graphop.make("hopper", xml_file=pendulum)


def test_argument_errors():
    with pytest.raises(ValueError, match="unknown family"):
        graphop.make("octopus")
    with pytest.raises(ValueError, match="is not supported"):
        graphop.make("hopper", ctrl_cost_weight=0.5)
    graphop.make("hopper", ctrl_cost_weight=1e-3, healthy_z_range=(0.7, float("inf")))
    with pytest.raises(TypeError, match="unexpected keyword"):
        graphop.make("hopper", colour="red")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium.make warns about the mode first
        with pytest.raises(ValueError, match="render_mode"):
            graphop.make("hopper", render_mode="rgb_array")
    with pytest.raises(ValueError, match="needs a variant"):
        graphop.make("hopper", "train")
    with pytest.raises(IndexError):
        graphop.make("hopper", "train", 99)
    with pytest.raises(ValueError, match="reset_noise_scale"):
        graphop.make("hopper", reset_noise_scale=-1.0)
