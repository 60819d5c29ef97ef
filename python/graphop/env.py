"""The gymnasium environment over graphop's Rust/MuJoCo 2.2.2 locomotion environments."""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _graphop
from ._names import family_name
from ._splits import Variant, splits

# gymnasium v5 keyword arguments whose value the Rust environment fixes: accepted only at
# gymnasium's default (read from the Rust task constants), refused otherwise.
_FIXED = (
    "forward_reward_weight",
    "ctrl_cost_weight",
    "healthy_reward",
    "healthy_z_range",
    "healthy_angle_range",
    "healthy_state_range",
    "frame_skip",
)
# Rendering arguments of gymnasium's MujocoEnv: meaningless without rendering, ignored.
_RENDERING = ("default_camera_config", "camera_id", "camera_name", "width", "height", "max_geom", "visual_options")


def _same(value: Any, default: Any) -> bool:
    if default is None:
        return value is None
    if isinstance(default, (tuple, list)):
        return len(value) == len(default) and all(float(a) == float(b) for a, b in zip(value, default))
    return float(value) == float(default)


class GraphopEnv(gymnasium.Env):
    """Hopper, Walker2d or HalfCheetah with gymnasium v5 semantics, on the canonical model
    or on a morphology variant of a benchmark split, stepped by graphop's Rust code over
    MuJoCo 2.2.2.

    Build it with :func:`graphop.make` or ``gymnasium.make("graphop/Hopper-v5", ...)``
    (which add gymnasium's ``TimeLimit`` of 1000 steps). Observations are gymnasium's
    (``qpos[1:]`` and ``qvel``, clipped to ±10 for Hopper and Walker2d), float64. Actions are
    normalized to ``[-1, 1]`` per actuator and mapped affinely onto each actuator's
    ctrlrange (exactly gymnasium's ``ctrl = action`` on the canonical ±1 ranges); they are
    converted to float64 before stepping and the control cost is computed on them.

    ``info`` holds gymnasium's terms (``x_position``, ``z_distance_from_origin`` for Hopper
    and Walker2d, ``x_velocity``, ``reward_forward``, ``reward_ctrl``, ``reward_survive``
    for Hopper and Walker2d) plus ``qpos`` and ``qvel`` (float64 arrays of the new state).

    Reset noise has gymnasium's distribution but is drawn by the Rust side from
    ``ChaCha8(seed)``: ``reset(seed=s)`` starts where ``cargo xtask rollout --seed s``
    starts; ``reset()`` without a seed draws the next Rust seed from ``self.np_random``.

    If MuJoCo reports a diverged state, the step returns ``truncated=True`` with
    ``info["diverged"] = True`` (and ``info["mujoco_warnings"]``). Stepping after the end of
    an episode (terminated or diverged) raises :class:`graphop.GraphopError` until
    ``reset``.

    Keyword arguments: ``terminate_when_unhealthy``, ``reset_noise_scale`` and
    ``exclude_current_positions_from_observation`` as in gymnasium; ``xml_file`` (a path) runs any MJCF model of the family; ``split``,
    ``variant`` (index inside the split or variant id) and ``profile`` pick a benchmark
    variant (see :func:`graphop.splits`). gymnasium's other reward and health arguments are
    accepted at their default values only, rendering arguments are ignored, and
    ``render_mode`` must be ``None``.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        family: str = "hopper",
        split: str | None = None,
        variant: int | str | None = None,
        *,
        profile: str = "quick",
        xml_file: str | os.PathLike | None = None,
        terminate_when_unhealthy: bool = True,
        reset_noise_scale: float | None = None,
        exclude_current_positions_from_observation: bool = True,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        self.family = family_name(family)
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported: graphop environments do not render")
        self.render_mode = None
        self.variant: Variant | None = None
        mjcf = self._model_text(split, variant, profile, xml_file)
        self._rust = _graphop.RustEnv(self.family, mjcf, bool(terminate_when_unhealthy))
        self.task_spec: dict[str, Any] = dict(self._rust.spec())
        self._check_kwargs(kwargs)
        scale = self.task_spec["reset_noise_scale"] if reset_noise_scale is None else float(reset_noise_scale)
        if not (math.isfinite(scale) and scale >= 0.0):
            raise ValueError(f"reset_noise_scale must be finite and >= 0, got {reset_noise_scale!r}")
        self._reset_noise_scale = scale
        self.dt: float = self._rust.dt
        self.frame_skip: int = self.task_spec["frame_skip"]
        self.init_qpos = np.asarray(self._rust.qpos0, dtype=np.float64)
        self.metadata = {"render_modes": [], "render_fps": int(np.round(1.0 / self.dt))}
        self._with_x = not exclude_current_positions_from_observation
        obs_dim = self._rust.observation_dim + self._with_x
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self._rust.action_dim,), dtype=np.float32)

    def _model_text(self, split, variant, profile, xml_file) -> str:
        if split is None:
            if variant is not None:
                raise ValueError("a variant needs its split: make(family, split, variant)")
            if xml_file is None:
                return _graphop.canonical_mjcf(self.family)
            with open(xml_file, encoding="utf-8") as f:
                return f.read()
        if xml_file is not None:
            raise ValueError("give either xml_file or split and variant, not both")
        if variant is None:
            raise ValueError(f"split {split!r} needs a variant (an index inside the split or a variant id)")
        self.variant = splits(self.family, profile).variant(split, variant)
        return self.variant.mjcf

    def _check_kwargs(self, kwargs: dict[str, Any]) -> None:
        for name, value in kwargs.items():
            if name in _RENDERING:
                continue
            if name not in _FIXED:
                raise TypeError(f"GraphopEnv got an unexpected keyword argument {name!r}")
            default = self.task_spec[name]
            if not _same(value, default):
                raise ValueError(
                    f"{name}={value!r} is not supported: graphop's Rust environment fixes it at "
                    f"gymnasium v5's default {default!r} for {self.family}"
                )

    def _state_info(self, qpos: np.ndarray, qvel: np.ndarray) -> dict[str, Any]:
        info: dict[str, Any] = {"x_position": float(qpos[0])}
        if self.task_spec["healthy_z_range"] is not None:
            info["z_distance_from_origin"] = float(qpos[1] - self.init_qpos[1])
        info["qpos"] = qpos
        info["qvel"] = qvel
        return info

    def _observation(self, obs: list[float], qpos: np.ndarray) -> np.ndarray:
        if self._with_x:  # gymnasium's exclude_current_positions_from_observation=False
            return np.concatenate([qpos[:1], np.asarray(obs, dtype=np.float64)])
        return np.asarray(obs, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts an episode; see the class documentation for how ``seed`` is used."""
        super().reset(seed=seed)
        rust_seed = seed if seed is not None else int(self.np_random.integers(0, 2**63))
        obs = self._rust.reset(rust_seed, self._reset_noise_scale)
        qpos = np.asarray(self._rust.qpos(), dtype=np.float64)
        qvel = np.asarray(self._rust.qvel(), dtype=np.float64)
        return self._observation(obs, qpos), self._state_info(qpos, qvel)

    def set_state(self, qpos, qvel) -> np.ndarray:
        """Starts an episode from the MuJoCo state ``(qpos, qvel)`` (gymnasium's
        ``MujocoEnv.set_state`` after a reset) and returns its observation."""
        qpos = np.asarray(qpos, dtype=np.float64)
        obs = self._rust.reset_to_state(qpos.tolist(), np.asarray(qvel, dtype=np.float64).tolist())
        return self._observation(obs, qpos)

    def step(self, action):
        """One environment step (``frame_skip`` MuJoCo steps) with a normalized action."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action has shape {a.shape}, the action space {self.action_space.shape}")
        obs, reward, terminated, diverged, terms, qpos, qvel, warnings = self._rust.step(a.tolist())
        info: dict[str, Any] = dict(terms)
        info["qpos"] = np.asarray(qpos, dtype=np.float64)
        info["qvel"] = np.asarray(qvel, dtype=np.float64)
        if diverged:
            info["diverged"] = True
            info["mujoco_warnings"] = list(warnings)
        return self._observation(obs, info["qpos"]), float(reward), bool(terminated), bool(diverged), info

    def render(self):
        """graphop environments do not render."""
        return None
