"""Where the third-party assets and reference numbers are, for tests that use them."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("OSLECS_SHARED", ROOT.parent / "shared"))
ASSETS = SHARED / "assets"
REFERENCE = SHARED / "reference"


def asset(relpath: str) -> Path:
    """Path of a shared asset; skips the test with a reason when it is not there."""
    path = ASSETS / relpath
    if not path.is_file():
        pytest.skip(f"shared asset {relpath} not found under {ASSETS} (set OSLECS_SHARED)")
    return path


def reference(relpath: str) -> dict:
    """Parsed reference JSON for an asset (``relpath`` relative to assets/); skips if absent."""
    path = REFERENCE / (relpath + ".json")
    if not path.is_file():
        pytest.skip(f"reference {path} not found (set OSLECS_SHARED)")
    with open(path) as f:
        return json.load(f)


def _numpy_evaluator(model, clip_name, t):
    from tests.npref import evaluate_numpy

    return evaluate_numpy(model, clip_name, t)


def _oslecs_evaluator(model, clip_name, t):
    import numpy as np

    import oslecs

    pose = oslecs.evaluate(model, clip_name, t)
    return pose.joint_world_matrices, np.concatenate(pose.vertices), np.concatenate(pose.normals)


#: Reference tests run twice: through the slow numpy evaluator (is the loader right?) and through
#: ``oslecs.evaluate``, the crowd code path (are the systems right?). Each evaluator is
#: ``evaluate(model, clip, t) -> (world (J, 4, 4), vertices (V, 3), normals (V, 3))``.
EVALUATORS = pytest.mark.parametrize("evaluate", [_numpy_evaluator, _oslecs_evaluator], ids=["numpy", "oslecs"])
