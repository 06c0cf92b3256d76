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


def reference_files(kind: str, morph: bool = False) -> list:
    """Pytest params of the assets of ``kind`` ("bvh", "gltf", "md5") that the shared reference's
    index lists (``morph``: only those with morph targets; one skipped param when the reference is
    absent)."""
    index = REFERENCE / "index.json"
    if not index.is_file():
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"no reference index at {index}"))]
    with open(index) as f:
        files = json.load(f)["files"]
    return [pytest.param(e["asset"], id=e["asset"].split("/")[-1]) for e in files
            if e["kind"] == kind and (not morph or e.get("morph_targets"))]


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
