"""A world model written in Python scored on a split by the benchmark's own scoring."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import numpy as np

from . import _graphop
from ._names import family_name
from ._splits import Variant, splits

_HEADER = "family,split,variant,model,seed,metric,horizon,value"


@dataclass(frozen=True)
class Rollouts:
    """What a predictor is asked about one variant: ``n`` open-loop rollouts of ``horizon``
    steps, each from a recorded state of the variant's dataset under the recorded actions.

    ``observations`` (``n × obs_dim``) is the recorded observation at each start,
    ``actions`` (``n × horizon × action_dim``) the actions recorded after it (as passed to
    ``env.step``), ``qpos``/``qvel`` the recorded MuJoCo state at the start; ``segments`` and
    ``steps`` say where each start lies in the variant's dataset (segment index, step inside
    the segment; see :func:`graphop.load_dataset`). ``variant`` is the morphology (its
    multipliers, MJCF text and graph). All arrays are float64 except the int64 indices.
    """

    family: str
    split: str
    variant: Variant
    horizon: int
    observations: np.ndarray
    actions: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    segments: np.ndarray
    steps: np.ndarray


class Row(NamedTuple):
    """One ``metrics.csv`` row."""

    family: str
    split: str
    variant: str
    model: str
    seed: int
    metric: str
    horizon: int
    value: float


class Interval(NamedTuple):
    """An interquartile mean and its 95 % stratified-bootstrap interval."""

    iqm: float
    lo: float
    hi: float


@dataclass(frozen=True)
class Evaluation:
    """A predictor's scores on one split.

    ``rows`` are its ``metrics.csv`` rows (metric ``nmse``, one per variant and horizon, in
    the benchmark's order); ``errors`` maps each horizon to the IQM [95 % CI] over the
    variants, the numbers ``report.md``'s error table prints for a model.
    """

    family: str
    split: str
    model: str
    profile: str
    rows: tuple[Row, ...]
    errors: dict[int, Interval]
    _lines: tuple[str, ...] = field(repr=False)

    def csv(self) -> str:
        """The rows as ``metrics.csv`` writes them (header, then one line per row)."""
        return "\n".join((_HEADER, *self._lines)) + "\n"


Predictor = Callable[[Rollouts], "np.typing.ArrayLike"]


def _f64(data: bytearray, shape: tuple[int, ...]) -> np.ndarray:
    return np.frombuffer(data, dtype="<f8").reshape(shape)


def _prediction(predict_fn: Predictor, rollouts: Rollouts, obs_dim: int) -> bytes:
    predicted = np.asarray(predict_fn(rollouts), dtype=np.float64)
    n = rollouts.observations.shape[0]
    expected = (n, rollouts.horizon, obs_dim)
    if predicted.shape != expected:
        raise ValueError(
            f"predict_fn returned an array of shape {predicted.shape} for variant "
            f"{rollouts.variant.id}; expected {expected} (starts × horizon × obs_dim: the "
            "observations 1..horizon after each start)"
        )
    return np.ascontiguousarray(predicted, dtype="<f8").tobytes()


def evaluate(
    predict_fn: Predictor,
    family: str,
    split: str,
    horizons: Sequence[int] | None = None,
    *,
    profile: str = "quick",
    model: str = "python",
    seed: int = 0,
    results_dir: str | os.PathLike | None = None,
) -> Evaluation:
    """Scores ``predict_fn`` on ``split`` of ``family`` exactly as ``cargo xtask
    bench-splits`` scores its models and references.

    ``predict_fn`` is called once per evaluated variant with a :class:`Rollouts` and returns
    the predicted observations ``1..horizon`` after each start, shaped ``n × horizon ×
    obs_dim``. The starts, horizons, recorded actions and the error (squared error of each
    observation dimension divided by its training-split std, averaged) are the benchmark's,
    computed by its Rust code, so the rows equal ``metrics.csv``'s rows of a model that
    predicted the same values. ``horizons`` defaults to the profile's. The family's data is
    prepared as ``bench-splits`` prepares it under ``results_dir`` (default
    ``<cache>/results/<profile>`` beside :func:`graphop.default_data_dir`); passing a
    benchmark run's ``results/<profile>`` reuses its datasets.
    """
    family = family_name(family)
    if results_dir is None:
        from ._dataset import default_data_dir

        name = Path(str(profile)).stem
        results_dir = default_data_dir().parent / "results" / name
    scoring = _graphop.RustScoring(family, split, str(profile), os.fspath(results_dir))
    scored_horizons = list(scoring.horizons if horizons is None else horizons)
    manifest = splits(family, str(profile))
    raw_rows = []
    for index in range(len(scoring.variants)):
        vid, (n, horizon, obs_dim, action_dim, nq, nv), (segs, steps), raw = scoring.query(index)
        observations, actions, qpos, qvel = raw
        rollouts = Rollouts(
            family=family,
            split=split,
            variant=manifest.variant(split, vid),
            horizon=horizon,
            observations=_f64(observations, (n, obs_dim)),
            actions=_f64(actions, (n, horizon, action_dim)),
            qpos=_f64(qpos, (n, nq)),
            qvel=_f64(qvel, (n, nv)),
            segments=np.asarray(segs, dtype=np.int64),
            steps=np.asarray(steps, dtype=np.int64),
        )
        predicted = _prediction(predict_fn, rollouts, obs_dim)
        raw_rows.extend(scoring.score(index, model, seed, predicted, scored_horizons))
    errors = {h: Interval(iqm, lo, hi) for h, iqm, lo, hi in _graphop.summarize(raw_rows)}
    return Evaluation(
        family=family,
        split=split,
        model=model,
        profile=str(profile),
        rows=tuple(Row(*r[:8]) for r in raw_rows),
        errors=errors,
        _lines=tuple(r[8] for r in raw_rows),
    )
