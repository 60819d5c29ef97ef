"""graphop.evaluate: a Python predictor scored by the benchmark's own Rust scoring gives the
rows `cargo xtask bench-cell --reference` writes for the same predictions (no-change, and
MuJoCo itself stepped through the package's environment), byte for byte."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import xtask

import graphop

PROFILE = "smoke"


@pytest.fixture(scope="module")
def reference_lines(tmp_path_factory) -> list[str]:
    """The smoke profile's reference rows of hopper, as `bench-cell --reference` writes them
    (the sealed part file: a `# profile=…` line, the CSV header, the rows)."""
    out = tmp_path_factory.mktemp("bench")
    xtask("bench-cell", "--profile", PROFILE, "--family", "hopper", "--reference", "--out", str(out))
    lines = (out / "parts" / "hopper" / "reference.csv").read_text().splitlines()
    assert lines[0].startswith("# profile=") and lines[1] == "family,split,variant,model,seed,metric,horizon,value"
    return lines[2:]


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory):
    """A results directory of the package's own (its datasets collected by the wheel)."""
    return tmp_path_factory.mktemp("py-results")


def expected(lines: list[str], split: str, model: str) -> list[str]:
    return [l for l in lines if l.split(",")[1] == split and l.split(",")[3] == model and l.split(",")[5] == "nmse"]


def no_change(r: graphop.Rollouts) -> np.ndarray:
    return np.repeat(r.observations[:, None, :], r.horizon, axis=1)


def sim_true(r: graphop.Rollouts) -> np.ndarray:
    """MuJoCo on the variant itself from each recorded start, as the benchmark's `sim-true`
    reference predicts: the simulated increment added to the recorded start."""
    env = graphop.make(r.family, r.split, r.variant.id, profile=PROFILE, terminate_when_unhealthy=False).unwrapped
    out = np.empty((len(r.observations), r.horizon, r.observations.shape[1]))
    for i, (o0, qpos, qvel, actions) in enumerate(zip(r.observations, r.qpos, r.qvel, r.actions)):
        first = env.set_state(qpos, qvel)
        last = first
        for t, a in enumerate(actions):
            obs, _, _, diverged, _ = env.step(a)
            if not diverged:
                last = obs
            out[i, t] = o0 + (last - first)
    return out


@pytest.mark.parametrize("split", ["train", "extrapolation", "composition"])
def test_no_change_rows_equal_the_benchmark(reference_lines, results_dir, split):
    ev = graphop.evaluate(no_change, "hopper", split, profile=PROFILE, model="no-change", results_dir=results_dir)
    want = expected(reference_lines, split, "no-change")
    assert want, f"no no-change rows for {split}"
    assert ev.csv().splitlines()[1:] == want
    assert [r.model for r in ev.rows] == ["no-change"] * len(want)
    assert sorted(ev.errors) == sorted({r.horizon for r in ev.rows})
    for h, ci in ev.errors.items():
        values = [r.value for r in ev.rows if r.horizon == h]
        assert ci.lo <= ci.iqm <= ci.hi and min(values) <= ci.iqm <= max(values)


def test_mujoco_through_the_package_env_equals_sim_true(reference_lines, results_dir):
    ev = graphop.evaluate(sim_true, "hopper", "extrapolation", profile=PROFILE, model="sim-true", results_dir=results_dir)
    assert ev.csv().splitlines()[1:] == expected(reference_lines, "extrapolation", "sim-true")


def test_a_subset_of_horizons_gives_those_rows(reference_lines, results_dir):
    ev = graphop.evaluate(no_change, "hopper", "interpolation", [1, 10], profile=PROFILE, model="no-change", results_dir=results_dir)
    want = [l for l in expected(reference_lines, "interpolation", "no-change") if l.split(",")[6] in ("1", "10")]
    assert ev.csv().splitlines()[1:] == want


def test_a_bad_prediction_is_a_clear_error(results_dir):
    with pytest.raises(ValueError, match=r"expected \(\d+, 25, 11\)"):
        graphop.evaluate(lambda r: no_change(r)[:, :-1], "hopper", "train", profile=PROFILE, results_dir=results_dir)
    with pytest.raises(graphop.GraphopError, match="diverged"):
        graphop.evaluate(lambda r: no_change(r) * np.nan, "hopper", "train", profile=PROFILE, results_dir=results_dir)
    with pytest.raises(graphop.GraphopError, match="horizon 99"):
        graphop.evaluate(no_change, "hopper", "train", [99], profile=PROFILE, results_dir=results_dir)
    with pytest.raises(graphop.GraphopError, match="families"):
        graphop.evaluate(no_change, "walker2d", "train", profile=PROFILE, results_dir=results_dir)
    with pytest.raises(graphop.GraphopError, match="no corner_test variants"):
        graphop.evaluate(no_change, "hopper", "corner_test", profile=PROFILE, results_dir=results_dir)
