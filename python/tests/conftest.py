"""Shared fixtures: the repository root and the Rust reference (`xtask`)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "data" / "models"


def xtask(*args: str) -> str:
    """Runs ``xtask`` (the binary in ``$GRAPHOP_XTASK``, else ``cargo run -p xtask``) and
    returns its stdout. Fails (never skips) when neither is available: the package is built
    from this workspace, so its Rust reference is always at hand."""
    binary = os.environ.get("GRAPHOP_XTASK")
    if binary:
        command = [binary, *args]
    elif shutil.which("cargo"):
        command = ["cargo", "run", "--quiet", "-p", "xtask", "--", *args]
    else:
        pytest.fail("the Rust reference needs $GRAPHOP_XTASK or cargo on PATH")
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        pytest.fail(f"{' '.join(command)} failed ({result.returncode}):\n{result.stderr}")
    return result.stdout


@pytest.fixture(scope="session")
def root() -> Path:
    """The workspace root."""
    return ROOT
