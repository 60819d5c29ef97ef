#!/usr/bin/env bash
# The Python package's CI: a fresh virtual environment with maturin, gymnasium, numpy and
# pytest from PyPI; the graphop wheel built from crates/graphop-py + python/ and installed;
# xtask built as the Rust reference; then python/tests (check_env on every family, rollouts
# bit for bit against `xtask rollout`, rewards recomputed from qpos/qvel, manifests,
# graphs and datasets against the published results and `xtask graph` / `xtask export`).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
target=${CARGO_TARGET_DIR:-$root/target}
venv=$target/python-ci/venv
wheels=$target/python-ci/wheels

rm -rf "$target/python-ci"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check \
  "maturin>=1.9,<2" "gymnasium>=1.0" "numpy>=1.24" "pytest>=7"
(cd python && "$venv/bin/maturin" build --release --out "$wheels")
"$venv/bin/pip" install --quiet --disable-pip-version-check "$wheels"/graphop-*.whl

# The Rust reference, built with the workspace's test feature set so that after `cargo test
# --workspace` (.ci/run) this only links the xtask binary.
cargo build --workspace --bins --tests
export GRAPHOP_XTASK=$target/debug/xtask

# From outside python/, so that `import graphop` is the installed wheel, not the source.
cd "$target/python-ci"
"$venv/bin/python" -c "import graphop, gymnasium; env = graphop.make('hopper', 'extrapolation', 0); env.reset(seed=0); env.step(env.action_space.sample())"
"$venv/bin/python" -m pytest -q -p no:cacheprovider "$root/python/tests"
